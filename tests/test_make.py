"""`stimuli make` end to end on a tiny config: synthesis, statistics, quantisation, caching."""
import csv
import logging

import pytest

from stimuli import cli

pytest.importorskip("mitsuba")


@pytest.fixture
def tiny_config(tmp_path):
    p = tmp_path / "config" / "tiny.toml"
    p.parent.mkdir()
    p.write_text("""
[output]
dir = "out"
cache_dir = "cache"
[materials]
names = ["impalla", "leather_dark"]
size = 8
per_ring = 2
supersample = 1
[quantize]
eps = [3, 9]
""")
    return p


def test_make_writes_statistics_indices_and_figures(tiny_config, caplog, capsys):
    root = tiny_config.parent.parent
    caplog.set_level(logging.INFO)
    assert cli.main(["make", "--config", str(tiny_config)]) == 0
    rows = {r["material"]: r for r in csv.DictReader((root / "out" / "statistics.csv").open())}
    assert set(rows) == {"impalla", "leather_dark"}
    for r in rows.values():
        assert int(r["ni"]) == int(r["nv"]) == 11
        assert int(r["k_eps3"]) >= int(r["k_eps9"]) >= 1
    q = root / "out" / "quantize"
    for name in rows:
        for f in ("index_eps3.npy", "index_eps9.npy", "k.csv", "maps.png", "k_vs_eps.png"):
            assert (q / name / f).stat().st_size > 0
    assert (q / "k_vs_eps.png").stat().st_size > 0
    assert (root / "out" / "statistics.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "sigma3" in capsys.readouterr().out

    # a second run re-uses both the synthesised BTFs and the indices, and says so
    caplog.clear()
    before = {p: p.stat().st_mtime_ns for p in (root / "cache").rglob("images.npy")}
    assert cli.main(["make", "--config", str(tiny_config)]) == 0
    assert "loading cached synthesis" in caplog.text and "cache hit" in caplog.text
    assert "synthesising" not in caplog.text
    assert before == {p: p.stat().st_mtime_ns for p in (root / "cache").rglob("images.npy")}
    # no temporary files are left anywhere
    assert not [p for p in root.rglob(".*tmp-*")]
