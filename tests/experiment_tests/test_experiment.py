"""The runner's pure parts: config, schedule, session files, refusals, simulated observers.

No window here (tests/test_experiment_window.py has those); the refusals below
happen before a window would open, and the CLI is called in-process.
"""
from __future__ import annotations

import csv
import os
import subprocess
import sys
from collections import Counter
from datetime import datetime

import numpy as np
from pathlib import Path

import pytest
from PIL import Image

from experiment import cli
from experiment import run as run_mod
from experiment.config import ExperimentConfig, load_experiment_config
from experiment.run import SessionError, participant_seed, plan_session
from experiment.schedule import build_schedule, schedule_seed, session_trials
from experiment.session_file import (HEADER, NAMES, RESPONSES, SIDES, TRIAL_TYPES, DataFileError, SessionFile,
                                     read_rows, repair_torn_tail, session_files, write_rows)
from experiment.simulate import load_model
from fixtures.experiment import answered_session, make_stimuli, write_config
from stimuli.configfile import ConfigError
from stimuli.manifest import read_manifest


def _rows(materials=("alu", "wool", "impalla"), eps=(3.0, 6.0, 9.0, 12.0, 15.0, 18.0),
          scenes=(("sphere", "point"), ("sphere", "grace"), ("bunny", "grassplain"))):
    out = []
    for m in materials:
        for o, i in scenes:
            for e in eps:
                out.append(dict(stimulus_id=f"{o}-{i}-{m}-{e:g}", pair_kind="reduction", material=m,
                                object=o, illumination=i, eps=e, reference_png=f"{o}{i}{m}.png",
                                test_png=f"{o}{i}{m}{e:g}.png", width=8, height=8))
    return out


# --- config ------------------------------------------------------------------------------------

def test_shipped_config_is_the_papers_protocol():
    cfg = load_experiment_config()
    assert cfg.timing.timeout_s == 10.0 and cfg.timing.pause_s == 2.0
    assert cfg.experiment.sessions == 2
    d = cfg.display
    assert (d.width_px, d.height_px, d.refresh_hz, d.gamma, d.viewing_distance_m, d.object_deg) == \
        (1600, 1200, 60.0, 2.2, 0.9, 9.0)
    assert abs(d.pixels_per_degree - 61.9) < 1.0         # 1600 px over 40.6 cm at 0.9 m
    assert cfg.text.question == "Can you spot any differences in the material covering the two objects?"
    assert cfg.simulate.params_for("alu", "sphere", "point")[0] == 14.0
    assert cfg.simulate.params_for("wool", "sphere", "point") == (9.0, 3.0, 0.05, 0.02)


def test_condition_overrides_inherit_and_the_specific_wins(tmp_path):
    p = tmp_path / "e.toml"
    p.write_text('[simulate]\nalpha = 8.0\n[simulate.conditions.alu]\nbeta = 5.0\n'
                 '[simulate.conditions."alu/sphere/point"]\nalpha = 12.0\n')
    sim = load_experiment_config(p).simulate
    assert sim.params_for("alu", "sphere", "point") == (12.0, 5.0, 0.05, 0.02)
    assert sim.params_for("alu", "bunny", "grassplain") == (8.0, 5.0, 0.05, 0.02)


@pytest.mark.parametrize("text, needle", [
    ("[timing]\ntimeout_s = 0\n", "e.toml: timing.timeout_s: expected a number > 0.0"),
    ("[keys]\nyes = ['y']\nno = ['y']\n", "e.toml: keys: a key is both yes and no"),
    ("[experiment]\nname = '../x'\n", "e.toml: experiment.name"),
    ("[display]\nbackground_rgb255 = [1, 2]\n", "display.background_rgb255: expected 3 values"),
    ("[simulate.conditions.alu]\nalpha = -1.0\n", "simulate.conditions.alu.alpha: expected a number > 0"),
    ("[simulate.conditions.alu]\nalfa = 1.0\n", "simulate.conditions.alu.alfa: unknown key"),
    ("[simulate]\ngamma = 0.6\nlam = 0.5\n", "gamma + lam must be < 1"),
    ("[display]\nwidth = 3\n", "display.width: unknown key"),
])
def test_config_errors_name_file_and_key(tmp_path, text, needle):
    p = tmp_path / "e.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_experiment_config(p)
    assert needle in str(e.value)


# --- schedule ----------------------------------------------------------------------------------

def test_schedule_is_seeded_reproducible_and_independent_of_row_order():
    rows = _rows()
    a = build_schedule(rows, "P01", 2, 123)
    b = build_schedule(list(reversed(rows)), "P01", 2, 123)
    assert a == b
    c = build_schedule(rows, "P01", 2, 124)
    assert [t.stimulus_id for t in a] != [t.stimulus_id for t in c]
    # the seed depends on participant, settings and stimulus set
    assert schedule_seed("P01", "k", "s") == schedule_seed("P01", "k", "s")
    assert len({schedule_seed("P01", "k", "s"), schedule_seed("P02", "k", "s"),
                schedule_seed("P01", "k2", "s"), schedule_seed("P01", "k", "s2")}) == 4
    cfg = ExperimentConfig()
    assert participant_seed(cfg, "P01", rows) == participant_seed(cfg, "P01", list(reversed(rows)))
    assert participant_seed(cfg, "P01", rows) != participant_seed(cfg, "P01", rows[:-1])


@pytest.mark.parametrize("sessions", [1, 2, 3, 7])
def test_sessions_are_disjoint_complete_and_side_balanced(sessions):
    rows = _rows()                                                  # 54 stimuli
    trials = build_schedule(rows, "P01", sessions, 99)
    per = [session_trials(trials, s) for s in range(1, sessions + 1)]
    ids = [[t.stimulus_id for t in p] for p in per]
    assert sorted(sum(ids, [])) == sorted(r["stimulus_id"] for r in rows)    # complete, once each
    assert max(map(len, per)) - min(map(len, per)) <= 1                     # near-equal sessions
    for p in per:
        assert [t.trial for t in p] == list(range(1, len(p) + 1))
        sides = Counter(t.full_side for t in p)
        assert abs(sides["left"] - sides["right"]) <= 1
        for eps in {t.eps for t in p}:                              # also within every ε level
            s = Counter(t.full_side for t in p if t.eps == eps)
            assert abs(s["left"] - s["right"]) <= 1
        for t in p:
            ref, test = t.row["reference_png"], t.row["test_png"]
            assert (t.left_png, t.right_png) == ((ref, test) if t.full_side == "left" else (test, ref))


def test_side_balance_over_many_participants_is_not_fixed():
    rows = _rows(materials=("alu",), scenes=(("sphere", "point"),))
    first = [build_schedule(rows, "x", 1, seed)[0].full_side for seed in range(200)]
    assert 70 < first.count("left") < 130                           # random, not always one side


def test_catch_and_practice_trials_are_marked():
    rows = _rows(materials=("alu", "wool"), scenes=(("sphere", "point"),))   # 2 conditions x 6 eps
    trials = build_schedule(rows, "P01", 2, 5, catch_per_condition=3, practice_trials=2)
    kinds = Counter(t.trial_type for t in trials)
    assert kinds == {"main": 12, "catch": 6, "practice": 4}
    for s in (1, 2):
        p = session_trials(trials, s)
        assert [t.trial_type for t in p[:2]] == ["practice", "practice"]
        assert "practice" not in {t.trial_type for t in p[2:]}
        assert Counter(t.trial_type for t in p)["catch"] == 3
    for t in trials:
        if t.trial_type == "catch":
            assert t.eps == 0.0 and t.left_png == t.right_png == t.row["reference_png"]
    main_ids = [t.stimulus_id for t in trials if t.trial_type == "main"]
    assert len(main_ids) == len(set(main_ids)) == 12


# --- session files -----------------------------------------------------------------------------

def _full_row(**kw):
    row = {n: "x" for n in NAMES}
    row.update(session=1, trial=1, eps=3.0, rt=0.5, timed_out=0, onset=1.0, pause_s=2.0, schedule_seed=7,
               screen_width_px=1600, screen_height_px=1200, refresh_hz=60.0, gamma=2.2,
               viewing_distance_m=0.9, screen_width_cm=40.6, object_deg=9.0, window_width_px=1600,
               window_height_px=1200, measured_refresh_hz=None, timeout_s=10.0, pause_target_s=2.0,
               age=None, sex=None, vision=None, response="yes", trial_type="main", full_side="left", design="constant")
    row.update(kw)
    if "stimulus_id" not in kw:                  # the schedule shows a main stimulus once
        row["stimulus_id"] = f"s{row['trial']}"
    return row


def test_session_file_appends_complete_rows_and_never_overwrites(tmp_path):
    now = datetime(2026, 5, 1, 14, 30, 12, 345000)
    a = SessionFile.create(tmp_path, "P01", "exp", now)
    a.append(_full_row(trial=1))
    a.append(_full_row(trial=2, rt=None, timed_out=1, response="no"))
    assert a.path.name == "P01_exp_2026-05-01_14h30.12.345.csv"
    # the rows are on disk before close
    assert [r["trial"] for r in read_rows(a.path)] == [1, 2]
    a.close()
    before = a.path.read_bytes()
    b = SessionFile.create(tmp_path, "P01", "exp", now)          # same name: a new file, not the old
    b.close()
    assert b.path != a.path and a.path.read_bytes() == before
    assert session_files(tmp_path, "P01", "exp") == [a.path, b.path]        # oldest first
    assert session_files(tmp_path, "P0", "exp") == [] and session_files(tmp_path, "P01", "ex") == []
    rows = read_rows(a.path)
    assert rows[1]["rt"] is None and rows[1]["timed_out"] == 1 and rows[0]["eps"] == 3.0
    with pytest.raises(DataFileError, match="column 'response'"):
        a2 = SessionFile.open_append(a.path)
        a2.append(_full_row(response=None))
    assert a.path.read_bytes() == before                          # nothing half-written


@pytest.mark.parametrize("tail", [b"x,P01,1,3,ma", b"\x00\x00\x00\x00", b"x,P01\n"])
def test_torn_last_line_goes_to_a_sidecar(tmp_path, tail):
    f = SessionFile.create(tmp_path, "P01", "exp", datetime(2026, 5, 1))
    f.append(_full_row(trial=1))
    f.append(_full_row(trial=2))
    f.close()
    good = f.path.read_bytes()
    with open(f.path, "ab") as fh:
        fh.write(tail)
    with pytest.raises(DataFileError, match=r"line 4: a torn last line"):
        read_rows(f.path)
    logged = []
    sidecar = repair_torn_tail(f.path, log=logged.append)
    assert sidecar.read_bytes() == tail and f.path.read_bytes() == good
    assert "torn last line" in logged[0]
    assert repair_torn_tail(f.path) is None                         # nothing more to repair
    # a broken line that is not the last is not ours to cut
    with open(f.path, "ab") as fh:
        fh.write(b"broken\n" + good.splitlines(keepends=True)[-1])
    repair_torn_tail(f.path)
    with pytest.raises(DataFileError, match=f"line 4: 1 fields, expected {len(NAMES)}"):
        read_rows(f.path)


def test_header_is_the_session_file_contract(tmp_path):
    f = SessionFile.create(tmp_path, "P01", "exp", datetime(2026, 5, 1))
    f.close()
    assert f.path.read_text() == HEADER
    assert next(csv.reader(open(f.path))) == list(NAMES)


def test_whole_file_writer_writes_the_runners_bytes(tmp_path):
    rows = [_full_row(trial=1, rt=0.1 + 0.2, manifest="a,b.csv"),     # quoted: a comma in a cell
            _full_row(trial=2, rt=None, timed_out=1, response="no", manifest="a,b.csv")]
    with SessionFile.create(tmp_path, "P01", "exp", datetime(2026, 5, 1), durable=False) as f:
        for r in rows:
            f.append(r)
    whole = write_rows(tmp_path / "whole.csv", rows)
    assert whole.read_bytes() == f.path.read_bytes()
    assert read_rows(whole)[0]["rt"] == 0.1 + 0.2 and read_rows(whole)[1]["manifest"] == "a,b.csv"


@pytest.mark.parametrize("column, value, needle", [
    ("trial_type", "warmup", "expected one of main, catch, practice, got 'warmup'"),
    ("eps", "-1.0", "expected a number >= 0, got -1.0"),
    ("trial", "1", "duplicate trial 1 (also line 2)"),
])
def test_session_file_reader_names_row_and_column(tmp_path, column, value, needle):
    path = write_rows(tmp_path / "s.csv", [_full_row(trial=1), _full_row(trial=2)])
    lines = path.read_text().splitlines()
    cells = lines[2].split(",")
    cells[NAMES.index(column)] = value
    path.write_text("\n".join(lines[:2] + [",".join(cells)]) + "\n")
    with pytest.raises(DataFileError) as e:
        read_rows(path)
    assert str(e.value) == f"{path}: line 3, column {column!r}: {needle}"


# --- refusals before a session starts -----------------------------------------------------------

@pytest.fixture
def study(tmp_path):
    make_stimuli(tmp_path, materials=("alu", "wool"), eps=(3.0, 9.0))
    return tmp_path, write_config(tmp_path, experiment={"sessions": 2})


@pytest.mark.parametrize("pid", ["../evil", "a/b", "..", "", ".hidden", "P 01", "x" * 65, "P01\n"])
def test_participant_ids_that_could_escape_are_refused(study, capsys, pid):
    root, cfg = study
    rc = cli.main(["run", "--config", str(cfg), "--participant", pid, "--session", "1", "--no-gui"])
    err = capsys.readouterr().err
    assert rc == 2 and "participant" in err and "Traceback" not in err
    assert not (root / "results").exists() and not (root.parent / "evil").exists()


def test_missing_or_broken_stimuli_are_listed_and_nothing_starts(study, capsys):
    root, cfg = study
    rows = read_manifest(root / "manifest.csv")
    (root / rows[0]["test_png"]).unlink()                                  # missing
    (root / rows[1]["test_png"]).write_bytes(b"\x89PNG\r\n\x1a\n broken")  # undecodable
    Image.new("RGB", (50, 100)).save(root / rows[2]["test_png"])           # wrong size
    Image.new("RGB", (100, 100), (1, 2, 3)).save(root / rows[3]["test_png"])  # not the manifest's file
    rc = cli.main(["run", "--config", str(cfg), "--participant", "P01", "--session", "1", "--no-gui"])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err
    # all of this participant's two sessions together: the three problems are each named once
    rc2 = cli.main(["run", "--config", str(cfg), "--participant", "P01", "--session", "2", "--no-gui"])
    err += capsys.readouterr().err
    assert rc2 == 2
    assert err.count(f"{rows[0]['test_png']}: missing") == 1
    assert err.count("cannot be decoded") == 1
    assert err.count("50x100 px, the manifest says 100x100") == 1
    assert err.count("SHA-256 differs from the manifest's (test_sha256)") == 1
    assert not (root / "results").exists()
    assert cli.main(["check", "--config", str(cfg)]) == 2
    assert "4 problem(s)" in capsys.readouterr().err


def test_user_errors_exit_2_with_one_message(study, capsys, tmp_path):
    root, cfg = study
    cases = [
        (["run", "--config", str(cfg), "--participant", "P01", "--session", "3", "--no-gui"], "session 3"),
        (["run", "--config", str(cfg), "--no-gui"], "--participant and --session required"),
        (["run", "--config", str(root / "nope.toml"), "--no-gui"], "cannot read configuration"),
    ]
    for argv, needle in cases:
        assert cli.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert needle in err and "Traceback" not in err, (argv, err)
    (root / "manifest.csv").write_text("stimulus_id\nx\n")
    assert cli.main(["check", "--config", str(cfg)]) == 2
    assert "manifest.csv: header lacks column" in capsys.readouterr().err


def test_a_session_is_not_run_twice_and_changed_schedules_are_refused(study, capsys):
    root, cfg_path = study
    cfg = load_experiment_config(cfg_path)
    # Pretend session 1 ran: two answered trials, written as the runner writes them.
    plan = plan_session(cfg, "P01", 1, resume=False)
    f = SessionFile.create(cfg.results_path, "P01", "test", datetime.now())
    from experiment.run import _constant_fields, _trial_fields
    const = _constant_fields(cfg, plan, datetime.now().isoformat(), "human")
    for t in plan.trials[:2]:
        f.append(dict(const, **_trial_fields(t), response="yes", rt=0.5, timed_out=0, onset=1.0, pause_s=2.0))
    f.close()
    argv = ["run", "--config", str(cfg_path), "--participant", "P01", "--session", "1", "--no-gui"]
    assert cli.main(argv) == 2 and "--resume" in capsys.readouterr().err
    again = plan_session(cfg, "P01", 1, resume=True)
    assert [t.trial for t in again.todo] == [t.trial for t in plan.trials[2:]]
    assert again.file == f.path
    # another participant's data are not this one's
    assert plan_session(cfg, "P01x", 1, resume=False).previous == []
    # session 2 after a change of the schedule settings would overlap session 1: refused
    cfg_path.write_text(cfg_path.read_text().replace('sessions = 2', 'sessions = 2\nseed_salt = "new"'))
    assert cli.main(["run", "--config", str(cfg_path), "--participant", "P01", "--session", "2",
                     "--no-gui"]) == 2
    assert "another schedule" in capsys.readouterr().err


# --- simulated observers -----------------------------------------------------------------------

def test_simulated_sessions_have_the_session_file_format(study, capsys):
    root, cfg = study
    assert cli.main(["simulate", "--config", str(cfg), "--participants", "3", "--seed", "4"]) == 0
    files = sorted((root / "results" / "simulated").glob("*.csv"))
    assert len(files) == 6                                        # 3 observers x 2 sessions
    all_rows = [r for f in files for r in read_rows(f)]
    assert {r["observer"] for r in all_rows} == {"simulated:weibull"}
    # the thresholds the observers' psychometric functions imply, for the analysis report
    from experiment.psychometric import threshold
    pred = (root / "results" / "simulated" / "model" / "predicted_thresholds.csv").read_text().splitlines()[1:]
    m, o, i, value, status, model = pred[0].split(",")
    from experiment.config import load_experiment_config
    sim = load_experiment_config(cfg).simulate
    assert float(value) == pytest.approx(threshold(0.25, *sim.params_for(m, o, i), x_max=9.0).value)
    assert model == "weibull"
    assert {r["participant"] for r in all_rows} == {"sim01", "sim02", "sim03"}
    for pid in ("sim01", "sim02", "sim03"):
        mine = [r for r in all_rows if r["participant"] == pid]
        assert sorted(r["stimulus_id"] for r in mine) == sorted(
            r["stimulus_id"] for r in read_manifest(root / "manifest.csv"))
        assert {r["session"] for r in mine} == {1, 2}
    for r in all_rows:
        assert r["response"] in RESPONSES and r["full_side"] in SIDES and r["trial_type"] in TRIAL_TYPES
        assert r["psychopy_version"] is None and r["pause_s"] == 0.3
    # the same seed gives the same responses
    out2 = root / "again"
    assert cli.main(["simulate", "--config", str(cfg), "--participants", "3", "--seed", "4",
                     "--out", str(out2)]) == 0
    again = [r for f in sorted(out2.glob("*.csv")) for r in read_rows(f)]
    assert [r["response"] for r in again] == [r["response"] for r in all_rows]


def test_weibull_observers_follow_their_psychometric_function(tmp_path):
    p = tmp_path / "e.toml"
    p.write_text("[simulate]\nalpha = 8.0\nbeta = 3.0\ngamma = 0.1\nlam = 0.05\nalpha_spread = 0.0\n")
    cfg = load_experiment_config(p)
    rows = _rows(materials=("wool",), scenes=(("sphere", "point"),))
    model = load_model("weibull", cfg, None, rows)
    obs = model.draw_observers(2000, np.random.default_rng(0))
    row8 = next(r for r in rows if r["eps"] == 6.0)
    expected = 0.1 + 0.85 * (1 - np.exp(-(6.0 / 8.0) ** 3))
    assert abs(obs[0].p_yes(row8) - expected) < 1e-12
    assert abs(obs[0].p_yes(dict(row8, pair_kind="identical")) - 0.1) < 1e-12      # ψ(0) = γ
    spread = load_model("weibull", ExperimentConfig(), None, rows).draw_observers(2000, np.random.default_rng(1))
    log_scale = np.log([o.alpha_scale for o in spread])
    assert abs(log_scale.std() - 0.2) < 0.02                       # the configured spread


def test_help_of_every_command():
    for argv in (["--help"], ["run", "--help"], ["simulate", "--help"], ["check", "--help"]):
        r = subprocess.run([sys.executable, "-m", "experiment.cli", *argv], capture_output=True, text=True,
                           env=dict(os.environ, DISPLAY=""))
        assert r.returncode == 0 and "usage:" in r.stdout, argv


def test_image_observers_write_the_same_files_and_compare_each_pair_once(study, tmp_path):
    """``--model image`` (issue 8): answers come from the pair's images."""
    root, _ = study
    obs = root / "config" / "observer.toml"
    text = (Path(__file__).resolve().parents[2] / "config" / "observer.toml").read_text()
    obs.write_text(text.replace('cache_dir = "cache/difference"', f'cache_dir = "{root / "diffcache"}"'))
    cfg = write_config(root, experiment={"sessions": 2}, simulate={"observer_config": str(obs)})
    assert cli.main(["simulate", "--config", str(cfg), "--model", "image", "--participants", "2"]) == 0
    files = sorted((root / "results" / "simulated").glob("*.csv"))
    assert len(files) == 4
    rows = [r for f in files for r in read_rows(f)]
    assert {r["observer"] for r in rows} == {"simulated:image"}
    pred = (root / "results" / "simulated" / "model" / "predicted_thresholds.csv").read_text().splitlines()
    assert pred[0] == "material,object,illumination,eps_hat,status,model"
    assert len(pred) == 1 + 2 and all(line.endswith(",image") for line in pred[1:])   # 2 conditions
    assert len(rows) == 2 * len(read_manifest(root / "manifest.csv"))
    # (the cache's own .build.lock is no comparison)
    cached = sorted(p for p in (root / "diffcache").rglob("*") if p.is_file() and not p.name.startswith("."))
    assert len(cached) == len(read_manifest(root / "manifest.csv"))      # one comparison per pair
    mtimes = [p.stat().st_mtime_ns for p in cached]
    assert cli.main(["simulate", "--config", str(cfg), "--model", "image", "--participants", "2",
                     "--out", str(root / "again")]) == 0
    assert [p.stat().st_mtime_ns for p in cached] == mtimes


# --- one session, one writer, one reader ---------------------------------------------------------

def _next_row(cfg, plan, t):
    from experiment.run import _constant_fields, _trial_fields
    const = _constant_fields(cfg, plan, plan.previous[0]["date"], "human")
    return dict(const, **_trial_fields(t), response="no", rt=0.7, timed_out=0, onset=50.0, pause_s=2.0)


def test_a_last_row_that_lost_only_its_newline_is_torn_before_anything_is_appended(study):
    """What a power cut can leave: the last complete row without its newline.  --resume must not
    append the next row onto that line (79 fields), and analyze must not take it as complete."""
    root, cfg_path = study
    cfg = load_experiment_config(cfg_path)
    path, _ = answered_session(cfg, "P01", 2)
    whole = path.read_bytes()
    path.write_bytes(whole[:-1])                                   # truncate -s -1
    with pytest.raises(DataFileError, match=r"line 3: a torn last line"):
        read_rows(path)
    logged = []
    plan = plan_session(cfg, "P01", 1, resume=True, log=logged.append)
    assert [r["trial"] for r in plan.previous] == [1] and plan.todo[0].trial == 2   # trial 2 is shown again
    sidecar, = path.parent.glob(path.name + ".torn-*")
    assert sidecar.read_bytes() == whole.splitlines(keepends=True)[-1][:-1]
    assert "torn last line (line 3" in logged[0]
    with SessionFile.open_append(plan.file) as f:
        f.append(_next_row(cfg, plan, plan.todo[0]))
    assert [r["trial"] for r in read_rows(path)] == [1, 2]


def test_a_complete_last_row_with_a_bad_value_is_refused_not_cut_as_torn(study):
    """Only a torn line is moved aside; a whole row that analyze refuses ("maybe") stays and stops --resume."""
    root, cfg_path = study
    cfg = load_experiment_config(cfg_path)
    path, _ = answered_session(cfg, "P01", 2)
    lines = path.read_text().splitlines(keepends=True)
    lines[-1] = lines[-1].replace(",yes,", ",maybe,")
    path.write_text("".join(lines))
    before = path.read_bytes()
    with pytest.raises(SessionError) as e:
        plan_session(cfg, "P01", 1, resume=True)
    msg = str(e.value)
    assert f"{path}: line 3, column 'response': expected yes or no, got 'maybe'" in msg
    assert "analyze refuses this file too" in msg and "--resume" not in msg
    assert path.read_bytes() == before and not list(path.parent.glob("*.torn-*"))


def test_resume_refuses_rows_that_would_change_the_session(study, monkeypatch, capsys):
    """A resume after the config changed would write rows that analyze refuses (one session per file)."""
    root, cfg_path = study
    cfg = load_experiment_config(cfg_path)
    path, _ = answered_session(cfg, "P01", 1)
    cfg_path.write_text(cfg_path.read_text().replace("timeout_s = 3.0", "timeout_s = 5.0"))
    monkeypatch.setattr(run_mod, "open_window", lambda *a, **k: pytest.fail("the window opened"))
    argv = ["run", "--config", str(cfg_path), "--participant", "P01", "--session", "1", "--no-gui", "--resume"]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert f"cannot go on in {path}" in err and "column 'timeout_s': 5.0 now, 3.0 in the session's rows" in err


def test_a_second_run_of_a_session_is_refused_before_its_window_opens(study, monkeypatch, capsys):
    root, cfg_path = study
    cfg = load_experiment_config(cfg_path)
    lock = cfg.results_path / "P01_test_session1.lock"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time\nfrom experiment.session_file import session_lock\n"
         f"with session_lock({str(cfg.results_path)!r}, 'P01', 'test', 1):\n"
         "    print('locked', flush=True)\n    time.sleep(60)\n"],
        stdout=subprocess.PIPE, text=True, env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
    try:
        assert holder.stdout.readline().strip() == "locked"
        opened = []

        def no_window(*a, **k):
            opened.append(1)
            raise run_mod.SessionError("no window in this test")
        monkeypatch.setattr(run_mod, "open_window", no_window)
        argv = ["run", "--config", str(cfg_path), "--participant", "P01", "--session", "1", "--no-gui"]
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert f"{lock} is locked by pid {holder.pid}" in err and "Traceback" not in err
        assert not opened and session_files(cfg.results_path, "P01", "test") == []
        # another session of the same participant is not this one
        assert cli.main([*argv[:-3], "--session", "2", "--no-gui"]) == 2
        assert "no window in this test" in capsys.readouterr().err
    finally:
        holder.kill()                                # SIGKILL: the kernel releases the lock
        holder.wait()
    assert cli.main(argv) == 2                       # a killed run never blocks the next one
    err = capsys.readouterr().err
    assert "no window in this test" in err and "locked" not in err


def test_check_without_a_participant_names_no_session(study, capsys):
    root, cfg = study
    rows = read_manifest(root / "manifest.csv")
    (root / rows[0]["test_png"]).unlink()
    assert cli.main(["check", "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert "session 0" not in err and "cannot start" not in err
    assert f"{root / 'manifest.csv'}: 1 problem(s) with its stimuli; no session can start" in err


def test_ctrl_c_during_a_write_waits_until_the_line_is_whole(tmp_path, monkeypatch):
    """The runner stops on Ctrl-C and SIGTERM by raising; a raise inside a row's write would tear it."""
    import signal
    from experiment import session_file as SF
    f = SessionFile.create(tmp_path, "P01", "exp", datetime(2026, 5, 1))
    real = SF._write_all

    def interrupted_write(fd, data):
        real(fd, data[:10])
        os.kill(os.getpid(), signal.SIGINT)          # Ctrl-C half-way through the line
        real(fd, data[10:])
    monkeypatch.setattr(SF, "_write_all", interrupted_write)
    # Ctrl-C as at a terminal, even where this test run was started with SIGINT ignored
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            f.append(_full_row(trial=1))
    finally:
        signal.signal(signal.SIGINT, old)
    f.close()
    assert [r["trial"] for r in read_rows(f.path)] == [1]


def test_files_written_with_the_old_exp_name_column_are_read_resumed_and_repaired(study):
    """The experiment-name column is ``expName``, as in PsychoPy's files; a file whose header still
    says ``exp_name`` (written before the rename) is read, analysed, torn-repaired and resumed."""
    from experiment.session_file import HEADER, KNOWN_HEADERS, NAMES
    assert NAMES[0] == "expName" and HEADER.startswith("expName,")
    root, cfg_path = study
    cfg = load_experiment_config(cfg_path)
    path, _ = answered_session(cfg, "P07", 2)
    new = path.read_bytes()
    old = new.replace(b"expName,", b"exp_name,", 1)
    assert old.startswith(KNOWN_HEADERS[1])
    path.write_bytes(old[:-1])                                     # an old file, its last line torn
    plan = plan_session(cfg, "P07", 1, resume=True, log=lambda m: None)
    assert [r["trial"] for r in plan.previous] == [1] and plan.todo[0].trial == 2
    with SessionFile.open_append(plan.file) as f:
        f.append(_next_row(cfg, plan, plan.todo[0]))
    rows = read_rows(path)
    assert [r["trial"] for r in rows] == [1, 2] and rows[0]["expName"] == cfg.experiment.name
    assert path.read_bytes().startswith(b"exp_name,")              # the file keeps its own header


def test_files_written_before_the_design_column_are_read_and_resumed_in_their_own_layout(study):
    """``design`` was added as the last column; a file without it is a constant-design session:
    read (design "constant"), resumed with lines of its own width, torn-repaired by its own header."""
    from experiment.session_file import HEADER, KNOWN_HEADERS
    root, cfg_path = study
    cfg = load_experiment_config(cfg_path)
    path, _ = answered_session(cfg, "P08", 2)
    lines = path.read_bytes().splitlines(keepends=True)
    assert lines[0] == HEADER.encode() and lines[0].endswith(b",design\n")
    old = b"".join(line[:line.rindex(b",")] + b"\n" for line in lines)
    assert old.startswith(KNOWN_HEADERS[2])
    path.write_bytes(old[:-1])                                     # an old file, its last line torn
    plan = plan_session(cfg, "P08", 1, resume=True, log=lambda m: None)
    assert [r["trial"] for r in plan.previous] == [1] and plan.previous[0]["design"] == "constant"
    with SessionFile.open_append(plan.file) as f:
        f.append(_next_row(cfg, plan, plan.todo[0]))
        with pytest.raises(DataFileError, match="written before column"):
            f.append(dict(_next_row(cfg, plan, plan.todo[0]), design="adaptive"))
    rows = read_rows(path)
    assert [r["trial"] for r in rows] == [1, 2] and {r["design"] for r in rows} == {"constant"}
    data = path.read_bytes()
    assert data.startswith(KNOWN_HEADERS[2]) and b"design" not in data
    assert len({line.count(b",") for line in data.splitlines()}) == 1     # every line as wide as the header
