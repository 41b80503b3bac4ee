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


def test_run_command_turns_user_errors_into_one_line_and_exit_2(capsys):
    from stimuli.cliutil import run_command
    from stimuli.configfile import ConfigError

    def fail(exc):
        def command():
            raise exc
        return command
    assert run_command("prog", lambda: 0) == 0
    assert run_command("prog", fail(ConfigError("c.toml: materials.size: expected an integer"))) == 2
    assert capsys.readouterr().err == "prog: error: c.toml: materials.size: expected an integer\n"
    assert run_command("prog", fail(FileNotFoundError(2, "No such file or directory", "x.csv"))) == 2
    assert "prog: error:" in capsys.readouterr().err
    assert run_command("prog", fail(LookupError("mine")), user_errors=(LookupError,)) == 2
    assert capsys.readouterr().err == "prog: error: mine\n"
    assert run_command("prog", fail(KeyboardInterrupt()), interrupted="stopped; kept X") == 130
    assert capsys.readouterr().err == "prog: stopped; kept X\n"
    with pytest.raises(ZeroDivisionError):             # a bug keeps its traceback
        run_command("prog", fail(ZeroDivisionError()))


@pytest.mark.parametrize("where", [
    "stimuli.configfile:ConfigError", "stimuli.materials.btf:BTFError", "stimuli.materials.resolve:MaterialError",
    "stimuli.manifest:ManifestError", "stimuli.scaling_file:ScalingFileError", "stimuli.pipeline:PipelineError",
    "stimuli.compression.pipeline:CompressError", "experiment.session_file:DataFileError",
    "experiment.predictions_file:PredictionsFileError", "experiment.simulate:ModelError",
    "experiment.run:SessionError", "experiment.run:StimulusImageError", "experiment.session_file:SessionLockedError",
    "analysis.data:DataError", "analysis.pipeline:AnalysisError",
    "analysis.pilot:PilotError"])
def test_every_layers_user_error_is_one_line_and_exit_2(where, capsys):
    """Each layer's user errors derive from stimuli.errors.UserError, which run_command reports."""
    import importlib

    from stimuli.cliutil import run_command
    mod, _, name = where.partition(":")
    exc = getattr(importlib.import_module(mod), name)

    def command():
        raise exc("f.csv: line 4, column 'eps': expected a number")
    assert run_command("prog", command) == 2
    assert capsys.readouterr().err == "prog: error: f.csv: line 4, column 'eps': expected a number\n"


def test_stimuli_help_loads_no_compression_solver():
    """``stimuli --help`` (and every non-compression command) does not pay for scipy.linalg."""
    code = "import sys, stimuli.cli; print('scipy.linalg' in sys.modules)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.stdout.strip() == "False", r.stderr


def test_common_arguments_override_the_materials_of_the_config(tmp_config):
    import argparse

    from stimuli.cliutil import add_common, config_from
    from stimuli.config import load_config

    p = add_common(argparse.ArgumentParser())
    base = load_config(tmp_config)
    assert config_from(p.parse_args(["--config", str(tmp_config)])) == base
    cfg = config_from(p.parse_args(["--config", str(tmp_config), "--size", "5", "--per-ring", "1", "--seed", "7"]))
    assert (cfg.materials.size, cfg.materials.per_ring, cfg.materials.seed) == (5, 1, 7)
    assert cfg.quantize == base.quantize and cfg.source == base.source


@pytest.mark.parametrize("command", ["make", "synth", "stats", "quantize", "compress", "sampling"])
def test_every_subcommand_reads_config(command, capsys):
    with pytest.raises(SystemExit):
        cli.main([command, "--help"])
    usage = capsys.readouterr().out
    assert "--config FILE" in usage
    for opt in ("--size", "--per-ring", "--seed"):         # the same common arguments everywhere
        assert opt in usage


#: Every console command of pyproject.toml, each with its sub-commands.
COMMANDS = {"stimuli.cli": ["make", "synth", "stats", "quantize", "compress", "sampling"],
            "experiment.cli": ["run", "simulate", "check"], "analysis.cli": [],
            "analysis.pilot": [], "analysis.calibration": []}


@pytest.mark.parametrize("module,sub", [(m, s) for m, subs in COMMANDS.items() for s in [None, *subs]])
def test_every_command_has_verbosity_and_a_description(module, sub):
    """``-v``/``-q`` in every command's and sub-command's --help, and a description that says what it does."""
    argv = [sub, "--help"] if sub else ["--help"]
    r = subprocess.run([sys.executable, "-m", module, *argv], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "-v, --verbose" in r.stdout and "-q, --quiet" in r.stdout
    body = r.stdout.split("\n\n")
    assert len(body) >= 3 and len(body[1].split()) >= 6, r.stdout      # usage, description, options


def test_console_scripts_name_every_command():
    import tomllib
    from pathlib import Path
    scripts = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())["project"]["scripts"]
    assert {v.split(":")[0] for v in scripts.values()} == set(COMMANDS)
    assert scripts["pilot"] == "analysis.pilot:console" and scripts["calibrate"] == "analysis.calibration:main"
    assert scripts["analyze"] == "analysis.cli:console"


def test_exit_now_flushes_the_log_and_the_streams(tmp_path):
    """``exit_now`` skips the interpreter's teardown but not what a user reads: a log file's last record,
    and stdout and stderr written to pipes (block-buffered, so lost by a bare ``os._exit``)."""
    log = tmp_path / "run.log"
    code = ("import logging, sys; from stimuli.cliutil import exit_now; "
            f"logging.getLogger().addHandler(logging.FileHandler({str(log)!r})); "
            "logging.getLogger().warning('last record'); print('out', end=''); print('err', end='', file=sys.stderr); "
            "exit_now(3)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert (r.returncode, r.stdout, r.stderr) == (3, "out", "err")
    assert log.read_text() == "last record\n"


def test_verbosity_on_the_command_or_its_sub_command_means_the_same():
    for argv in (["-v", "make"], ["make", "-v"]):
        args = cli.build_parser().parse_args(argv)
        assert args.verbose is True and args.quiet is False
    args = cli.build_parser().parse_args(["make"])
    assert args.verbose is False and args.quiet is False
