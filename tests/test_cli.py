import csv
import subprocess
import sys

import numpy as np
import pytest

from stimuli import cli


@pytest.mark.parametrize("module", ["stimuli.cli", "experiment.cli", "analysis.cli"])
def test_help(module):
    r = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "usage:" in r.stdout


def test_stats_on_cache_writes_table_and_csv(tmp_path, tmp_config, small_btf, capsys):
    path = small_btf.save(tmp_path / "rand")
    out = tmp_path / "o" / "stats.csv"
    assert cli.main(["stats", str(path), "--csv", str(out), "--config", str(tmp_config)]) == 0
    printed = capsys.readouterr().out
    assert "sigma3" in printed and "rand" in printed
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 1 and rows[0]["ni"] == "11" and rows[0]["nv"] == "6"
    assert np.isclose(float(rows[0]["sd_sigma3"]) ** 2, float(rows[0]["sigma3"]))
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]
    # the second time the statistics come from the cache, with the same values
    assert list((tmp_path / "cache" / "statistics").glob("*.json"))
    assert cli.main(["stats", str(path), "--csv", str(out), "--config", str(tmp_config)]) == 0
    assert list(csv.DictReader(out.open())) == rows


def test_user_errors_are_one_line_exit_2(tmp_path, tmp_config, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[materials]\nsize = -1\n")
    assert cli.main(["stats", "x", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.toml: materials.size" in err and "Traceback" not in err
    assert cli.main(["stats", "no_such_recipe_or_file", "--config", str(tmp_config)]) == 2
    assert "neither an existing file" in capsys.readouterr().err


def test_nan_in_cache_is_reported_with_material_name(tmp_path, tmp_config, small_btf, capsys):
    small_btf.images[2, 3, 0, 0, 0] = np.nan
    path = small_btf.save(tmp_path / "broken")
    assert cli.main(["stats", str(path), "--csv", str(tmp_path / "s.csv"),
                     "--config", str(tmp_config)]) == 2
    assert "broken" in capsys.readouterr().err and not (tmp_path / "s.csv").exists()
