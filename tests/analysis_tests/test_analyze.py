"""``analyze`` end to end on simulated session files: outputs, errors, recovery, determinism, scale."""
import dataclasses
import json
import math
import re
import subprocess
import sys

import numpy as np
import pytest

from analysis import fitting
from analysis import synthetic as Y
from analysis.cli import main
from analysis.config import AnalysisConfig
from analysis.pipeline import analyze
from fixtures.analysis import SIG, edit_cell, make_study, read_rows
from stimuli.scaling_file import load_scaling

CFG = AnalysisConfig(n_boot=100, workers=1)
EXPECTED = {"thresholds.csv", "fits.csv", "table3.csv", "observers.csv", "observer_fits.csv", "observer_spread.csv",
            "correlations.csv", "scaling.csv", "scaling.json", "report.html", "analysis.log", "curves_sphere.png",
            "curves_bunny.png", "pooled.png", "thresholds.png", "scaling.png", "observers.png"}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("study")
    m, files = make_study(root, observers=6, spread=0.1, compression=[("alu", "sphere", "point"),
                                                                      ("wool", "sphere", "point")])
    res = analyze(files, root / "out", CFG)
    return root, m, files, res


def test_outputs_written_atomically_and_report_self_contained(run):
    root, m, files, res = run
    names = {p.name for p in (root / "out").iterdir()}
    assert EXPECTED | {"compression.csv", "compression.png"} <= names
    assert not [n for n in names if n.startswith(".")]                 # no temporary files left
    html = (root / "out" / "report.html").read_text()
    srcs = re.findall(r'src="([^"]*)"', html)
    assert len(srcs) == len([n for n in names if n.endswith(".png")]) == 7
    assert all(s.startswith("data:image/png;base64,") for s in srcs)
    assert "http://" not in html and "https://" not in html and "<link" not in html
    for n in names:
        if n.endswith(".png"):
            assert (root / "out" / n).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_tables_cover_every_condition_and_pool(run):
    root, m, files, res = run
    fits = read_rows(root / "out" / "fits.csv")
    levels = {}
    for r in fits:
        levels.setdefault(r["level"], []).append(r)
    assert len(levels["condition"]) == 3 * 3                  # 3 materials × 3 scenes
    assert len(levels["scene"]) == 3                           # Figure 7: pooled over materials
    assert len(levels["material"]) == 3                        # Table 3 AVG: sphere over illuminations
    for r in levels["condition"]:
        assert r["best_family"] in ("weibull", "gumbel", "logistic")
        assert all(r[f"aic_{f}"] for f in ("weibull", "gumbel", "logistic"))
        assert int(r["n_trials"]) == 6 * 7                     # 6 observers × (6 ε + catch)
    thr = read_rows(root / "out" / "thresholds.csv")
    assert {r["p"] for r in thr} == {"0.25", "0.5", "0.75"}
    ok = [r for r in thr if r["status"] == "ok" and r["level"] == "condition"]
    assert ok and all(float(r["ci95_lo"]) <= float(r["ci68_lo"]) <= float(r["eps"]) <= float(r["ci68_hi"])
                      <= float(r["ci95_hi"]) for r in ok)
    t3 = read_rows(root / "out" / "table3.csv")
    assert [r["material"] for r in t3] == sorted(SIG)
    assert list(t3[0])[1].startswith("sphere/")               # the scaling object first, as in Table 3
    obs = read_rows(root / "out" / "observers.csv")
    assert [r["participant"] for r in obs][-1] == "*" and len(obs) == 7
    assert all(0 <= float(r["timeout_rate"]) <= 1 and float(r["rt_median"]) > 0 for r in obs)
    comp = read_rows(root / "out" / "compression.csv")
    assert len(comp) == 2 and all(int(r["n"]) == 6 for r in comp)


def test_scaling_file_agrees_with_tables(run):
    root, m, files, res = run
    sc = load_scaling(root / "out" / "scaling.json")
    assert sc.metric_units == "sd" and sc.cap == 6.0 and set(sc.s) == {"point", "grace"}
    rows = read_rows(root / "out" / "scaling.csv")
    for r in rows:
        if r["illumination"] != "average" and r["eps_sigma"]:
            assert float(r["eps_sigma"]) == pytest.approx(sc.eps_sigma(float(r["sigma3"]), r["illumination"]))
        if r["illumination"] == "average":
            assert float(r["eps_sigma"]) == pytest.approx(sc.eps_sigma(float(r["sigma3"])))
            assert 0 < float(r["kA"]) <= 6561
    # s is the least-squares solution of Σ3 s = Ê on that illumination's sphere thresholds
    pt = [r for r in rows if r["illumination"] == "point"]
    s3 = np.array([math.sqrt(float(r["sigma3"])) for r in pt])
    e = np.array([float(r["eps_hat_input"]) for r in pt])
    assert sc.s["point"] == pytest.approx(np.sum(s3 * e) / np.sum(s3 * s3))
    corr = read_rows(root / "out" / "correlations.csv")
    assert {(r["metric"], r["units"]) for r in corr} == {(f"sigma{i}", u) for i in (1, 2, 3) for u in ("sd", "variance")}


def test_cli_exit_codes_and_messages(run, tmp_path, capsys):
    root, m, files, res = run
    out = tmp_path / "o"
    assert main([*map(str, files), "--out", str(out), "--n-boot", "20", "-q", "--no-figures"]) == 0
    assert (out / "report.html").exists() and not list(out.glob("*.png"))
    bad = tmp_path / "bad.csv"
    bad.write_text(files[0].read_text())
    edit_cell(bad, 3, "eps", "x")
    out2 = tmp_path / "o2"
    assert main([str(bad), *map(str, files[1:]), "--out", str(out2), "-q"]) == 2
    err = capsys.readouterr().err
    assert f"{bad}: line 4, column 'eps'" in err and "Traceback" not in err
    assert not out2.exists()                                              # nothing written
    assert main([str(bad), *map(str, files[1:]), "--out", str(out2), "--skip-bad", "-q", "--n-boot", "0",
                 "--no-figures"]) == 0
    log = (out2 / "analysis.log").read_text()
    assert "skipped bad file" in log and str(bad) in log and "column 'eps'" in log
    cfg = tmp_path / "a.toml"
    cfg.write_text("[analysis]\nn_bot = 3\n")
    assert main([str(files[0]), "--config", str(cfg)]) == 2
    assert "a.toml: analysis.n_bot: unknown key" in capsys.readouterr().err
    assert main([str(tmp_path / "none.csv")]) == 2
    assert "cannot read" in capsys.readouterr().err


def test_the_console_command_ends_at_once_and_loses_nothing(run, tmp_path):
    """``python -m analysis.cli`` (the ``analyze`` console script) ends by ``exit_now``: its exit status,
    its last line on stdout (a pipe, so buffered), every output and the complete log are there; a user
    error still says what was wrong on stderr."""
    root, m, files, res = run
    out = tmp_path / "o"
    r = subprocess.run([sys.executable, "-m", "analysis.cli", *map(str, files), "--out", str(out), "--n-boot", "20",
                        "--workers", "2", "-q"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    names = {p.name for p in out.iterdir()}
    assert EXPECTED <= names and r.stdout == f"analyze: wrote {len(names)} files to {out}; report: {out / 'report.html'}\n"
    assert _without_seconds(out / "thresholds.csv")            # a whole table, header and rows
    log = (out / "analysis.log").read_text()
    assert log.endswith("\n") and "session file" in log
    r = subprocess.run([sys.executable, "-m", "analysis.cli", str(tmp_path / "none.csv")], capture_output=True,
                       text=True)
    assert r.returncode == 2 and "none.csv" in r.stderr and "Traceback" not in r.stderr


def test_cli_help_and_light_import():
    r = subprocess.run([sys.executable, "-m", "analysis.cli", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "--skip-bad" in r.stdout and "--manifest" in r.stdout
    code = ("import sys, analysis.cli, analysis.pipeline; "
            "bad = [m for m in ('matplotlib', 'mitsuba', 'drjit', 'psychopy', 'scipy') if m in sys.modules]; "
            "print(bad)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.stdout.strip() == "[]", r.stdout + r.stderr


def _without_seconds(path):
    """A CSV's rows without the ``seconds`` column (a fit's own wall time)."""
    rows = read_rows(path)
    return [{k: v for k, v in r.items() if k != "seconds"} for r in rows]


def test_deterministic_and_independent_of_workers(tmp_path, monkeypatch):
    """One process, or the files read in a worker and a pool of two for the fits and the figures: the same
    files, the same numbers to the last digit and the same figures, byte for byte."""
    import concurrent.futures as cf
    m, files = make_study(tmp_path, sig={"alu": SIG["alu"], "wool": SIG["wool"]},
                          scenes=(("sphere", "point"), ("sphere", "grace")), observers=4)
    cfg = dataclasses.replace(CFG, n_boot=60, observer_fits="none")
    a = analyze(files, tmp_path / "a", cfg)
    pools = []

    class Spy(cf.ProcessPoolExecutor):
        def __init__(self, *args, **kw):
            pools.append(kw.get("max_workers"))
            super().__init__(*args, **kw)

    monkeypatch.setattr(cf, "ProcessPoolExecutor", Spy)
    monkeypatch.setattr(fitting, "PARALLEL_MIN_REFITS", 1)
    b = analyze(files, tmp_path / "b", dataclasses.replace(cfg, workers=2))
    assert pools == [1, 2, 2]                          # the pool path ran: the files' reader, fits, figures
    assert len(a.records) == len(b.records) == 4 + 2 + 2
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "b").iterdir()) and "curves_sphere.png" in names
    for name in names:
        pa, pb = tmp_path / "a" / name, tmp_path / "b" / name
        if name.endswith(".csv"):
            assert _without_seconds(pa) == _without_seconds(pb), name
        elif name.endswith(".png"):
            assert pa.read_bytes() == pb.read_bytes(), name
    analyze(files, tmp_path / "c", dataclasses.replace(cfg, seed=1), figures=False)
    assert (tmp_path / "c" / "thresholds.csv").read_text() != (tmp_path / "a" / "thresholds.csv").read_text()


def test_recovers_known_psychometric_functions_with_many_observers(tmp_path):
    """400 identical observers: every condition's ε̂25 within its 95 % interval, close to the truth, and
    s close to the generating world's (thresholds = s·sd σ3 on the sphere)."""
    sig = {"alu": SIG["alu"], "leather_dark": SIG["leather_dark"], "wool": SIG["wool"]}
    world = Y.pilot_world(sig)
    m, files = make_study(tmp_path, sig=sig, scenes=(("sphere", "point"), ("sphere", "grace")), observers=400,
                          truth=world, sessions=1)
    res = analyze(files, tmp_path / "o", dataclasses.replace(CFG, n_boot=200, observer_fits="none"), figures=False)
    hits = 0
    for (mat, obj, ill), true in Y.true_thresholds(world, [(a, "sphere", i) for a in sig
                                                          for i in ("point", "grace")]).items():
        t = res.record("condition", mat, obj, ill).threshold(0.25)
        assert t["status"] == "ok"
        assert t["value"] == pytest.approx(true, rel=0.15, abs=0.4)
        hits += t["ci95"][0] <= true <= t["ci95"][1]
    assert hits >= 5                                                   # of 6, at 95 %
    for ill, s in res.section7.scaling.s.items():
        assert s == pytest.approx(Y.PILOT_S[ill], rel=0.08)
    best = [r for r in res.section7.correlations if r["best"] and r["units"] == "sd"]
    assert best[0]["metric"] == "sigma3" and best[0]["R"] > 0.95


def test_validation_against_a_saved_scaling(run, tmp_path):
    root, m, files, res = run
    val_sig = {"pulli": (285.0, 243.0, 153.8), "wallpaper": (185.0, 135.0, 56.0)}
    mv, fv = make_study(tmp_path, sig=val_sig, scenes=(("sphere", "point"), ("sphere", "grace")), observers=5,
                        truth=Y.pilot_world(val_sig))
    out = tmp_path / "val"
    assert main([*map(str, fv), "--out", str(out), "--scaling", str(root / "out" / "scaling.json"), "-q",
                 "--n-boot", "50"]) == 0
    v = read_rows(out / "validation.csv")
    assert {(r["sample"], r["illumination"]) for r in v} == {(s, i) for s in val_sig for i in ("point", "grace")}
    sc = load_scaling(root / "out" / "scaling.json")
    for r in v:
        assert float(r["eps_sigma"]) == pytest.approx(sc.eps_sigma(val_sig[r["sample"]][2], r["illumination"]))
        assert r["conservative"] in ("0", "1")
        assert (r["conservative"] == "1") == (float(r["eps_sigma"]) <= float(r["eps_hat"]))
    assert not (out / "scaling.json").exists() and (out / "validation.png").exists()


def test_a_saved_scaling_without_cap_is_capped_at_the_default(run, tmp_path):
    """``analyze --scaling`` (Section 8 rows, predictions) and ``stimuli`` read a file without ``cap``
    alike: the documented DEFAULT_CAP, not uncapped."""
    from analysis import predictions as P
    from analysis import section7 as S7
    from experiment import predictions_file
    from stimuli.scaling_file import DEFAULT_CAP
    root, m, files, res = run
    d = json.loads((root / "out" / "scaling.json").read_text())
    del d["cap"]
    d["s"] = {k: 10 * v for k, v in d["s"].items()}                  # large enough for the cap to matter
    p = tmp_path / "nocap.json"
    p.write_text(json.dumps(d))
    sc = load_scaling(p)
    assert sc.cap == DEFAULT_CAP
    sec = S7.run(res.records, res.dataset.manifest, CFG, sc)
    capped = 0
    for r in sec.rows:
        if r["illumination"] != "average":
            assert r["eps_sigma"] == sc.eps_sigma(r["sigma3"], r["illumination"]) <= DEFAULT_CAP
            capped += r["eps_sigma"] == DEFAULT_CAP
    assert capped and sec.validation
    assert all(v["eps_sigma"] == sc.eps_sigma(v["sigma3"], v["illumination"]) for v in sec.validation)
    pred = {}
    for f in predictions_file.find(files):
        pred.update(predictions_file.read(f))
    rows = P.compare(res.records, pred, res.dataset.manifest, sc)
    assert rows and all(r["eps_sigma"] <= DEFAULT_CAP for r in rows)


def test_validation_materials_in_one_run(tmp_path):
    m, files = make_study(tmp_path, scenes=(("sphere", "point"), ("sphere", "grace")), observers=4)
    cfg = dataclasses.replace(CFG, n_boot=0, validation=("wool",), leave_out=("alu",), observer_fits="none")
    res = analyze(files, tmp_path / "o", cfg, figures=False)
    roles = {r["material"]: r["role"] for r in res.section7.rows}
    assert roles == {"alu": "left_out", "leather_dark": "fit", "wool": "validation"}
    assert {r["sample"] for r in res.section7.validation} == {"wool"}
    # with alu left out and wool held out only leather_dark fits s
    rows = [r for r in res.section7.rows if r["material"] == "leather_dark" and r["illumination"] == "point"]
    assert res.section7.scaling.s["point"] == pytest.approx(rows[0]["eps_hat_input"] / rows[0]["metric"])
    assert {r["samples"] for r in res.section7.correlations} == {"all", "without alu"}
    with pytest.raises(ValueError, match="leave_out names material"):
        analyze(files, tmp_path / "x", dataclasses.replace(cfg, leave_out=("nosuch",)), figures=False)
    assert not (tmp_path / "x").exists()


def test_one_observer_and_degenerate_conditions(tmp_path):
    m, files = make_study(tmp_path, observers=1, sessions=1)
    res = analyze(files, tmp_path / "o", dataclasses.replace(CFG, n_boot=30), figures=True)
    conds = [r for r in res.records if r.group.level == "condition"]
    assert len(conds) == 9
    for r in conds:                                  # fitted and flagged, or NaN with the reason
        assert r.ok or (r.reason and math.isnan(r.alpha))
    assert (tmp_path / "o" / "report.html").exists()


def test_missing_levels_no_catch_trials_and_interrupted_sessions(tmp_path):
    m, files = make_study(tmp_path, observers=4, catch=False, scenes=(("sphere", "point"),))
    files = [f for f in files if not (f.name.startswith("S004") and read_rows(f)[0]["session"] == "2")]   # one session
    res = analyze(files, tmp_path / "o", dataclasses.replace(CFG, n_boot=30, observer_fits="none"), figures=False)
    for r in res.records:
        if r.ok:
            assert "no_zero_level" in r.flags
    obs = {r["participant"]: r for r in res.observers}
    assert obs["S004"]["sessions"] == 1 and obs["S001"]["sessions"] == 2


def test_huge_and_tiny_eps_are_equivariant(tmp_path):
    base = Y.Weibull.with_threshold(7.0)
    out = {}
    for scale in (1e-4, 1.0, 1e4):
        eps = tuple(e * scale for e in (3.0, 6.0, 9.0, 12.0, 15.0, 18.0))
        w = Y.Weibull(base.alpha * scale, base.beta, base.gamma, base.lam)
        m, files = make_study(tmp_path / f"s{scale}", sig={"alu": SIG["alu"]}, scenes=(("sphere", "point"),),
                              eps=eps, observers=30, truth=Y.constant_world(w), seed=3)
        res = analyze(files, tmp_path / f"o{scale}", dataclasses.replace(CFG, n_boot=0, observer_fits="none"),
                      figures=False)
        out[scale] = res.record("condition", "alu", "sphere", "point").threshold(0.25)["value"] / scale
    assert out[1e-4] == pytest.approx(out[1.0], rel=1e-3) and out[1e4] == pytest.approx(out[1.0], rel=1e-3)


def test_thousands_of_observers(tmp_path):
    w = Y.Weibull.with_threshold(6.0, beta=3.0)
    m, files = make_study(tmp_path, sig={"alu": SIG["alu"]}, scenes=(("sphere", "point"),), observers=2000,
                          truth=Y.constant_world(w), sessions=1, seed=5)
    res = analyze(files, tmp_path / "o", dataclasses.replace(CFG, n_boot=100, observer_fits="none"), figures=False)
    t = res.record("condition", "alu", "sphere", "point").threshold(0.25)
    assert len(res.dataset.trials) == 2000 * 7
    assert t["value"] == pytest.approx(6.0, abs=0.4) and t["ci95"][1] - t["ci95"][0] < 1.5


def test_compression_only_study(tmp_path):
    """The second experiment's files (pair_kind "compression") are analysable on their own (Figure 13)."""
    root = tmp_path
    mpath = root / "m.csv"
    Y.make_manifest(mpath, SIG, scenes=(), catch=False,
                    compression=[(a, "sphere", i) for a in SIG for i in ("point", "grace")])
    p_yes = {"alu": 0.6, "leather_dark": 0.1, "wool": 0.0}
    files = Y.simulate(mpath, root / "res", Y.pilot_world(SIG), n_observers=11, seed=1,
                       compression_yes=lambda mat, o, i: p_yes[mat])
    res = analyze(files, root / "o", CFG)
    rows = {(r["material"], r["illumination"]): r for r in res.compression}
    assert len(rows) == 6 and all(r["n"] == 11 for r in rows.values())
    for r in rows.values():
        assert r["se"] == pytest.approx(math.sqrt(r["mean"] * (1 - r["mean"]) / 11))
        assert r["hi_2se"] == pytest.approx(r["mean"] + 2 * r["se"])
    assert rows[("wool", "point")]["mean"] == 0 and rows[("wool", "point")]["detected"] is False
    assert (root / "o" / "compression.png").exists() and not (root / "o" / "scaling.json").exists()


def test_pilot_runs_on_synthetic_observers(tmp_path, capsys):
    from analysis import pilot
    cfg = tmp_path / "config" / "p.toml"
    cfg.parent.mkdir()
    cfg.write_text('[output]\ndir = "out"\n[materials]\nnames = ["alu", "wool", "leather_dark"]\n'
                   '[quantize]\neps = [3, 9, 15]\n')
    assert pilot.main(["--config", str(cfg), "--observers", "3", "--n-boot", "20", "--synthetic"]) == 0
    out = capsys.readouterr().out
    assert "report:" in out and (tmp_path / "out" / "pilot" / "synthetic" / "analysis" / "report.html").exists()
    truth = json.loads((tmp_path / "out" / "pilot" / "synthetic" / "truth.json").read_text())
    assert len(truth["conditions"]) == 3 * 5


def test_rerun_removes_stale_outputs(run, tmp_path):
    root, m, files, res = run
    out = tmp_path / "o"
    analyze(files, out, dataclasses.replace(CFG, n_boot=0), figures=False)
    (out / "keep.txt").write_text("mine")
    assert (out / "scaling.json").exists()
    cfg = dataclasses.replace(CFG, n_boot=0, scaling_object="teapot", observer_fits="none")   # no scaling now
    analyze(files, out, cfg, figures=False)
    assert not (out / "scaling.json").exists() and not (out / "observer_fits.csv").exists()
    assert (out / "keep.txt").read_text() == "mine" and (out / "fits.csv").exists()


def test_predictions_beside_the_fits(run):
    from experiment.predictions_file import PREDICTIONS_FILE
    root, m, files, res = run
    assert (files[0].parent / PREDICTIONS_FILE).exists()                # written by the generator
    rows = read_rows(root / "out" / "predicted.csv")
    assert len(rows) == 9
    truth = Y.true_thresholds(Y.pilot_world(SIG), [(r["material"], r["object"], r["illumination"]) for r in rows])
    for r in rows:
        assert float(r["predicted"]) == pytest.approx(truth[(r["material"], r["object"], r["illumination"])])
    assert "Model predictions beside the fits" in (root / "out" / "report.html").read_text()
    # beside them what the variance metric predicts: eps_sigma = min(s·σ3, cap) with this run's s
    scaling = load_scaling(root / "out" / "scaling.json")
    for r in rows:
        if r["illumination"] in scaling.s:
            assert float(r["eps_sigma"]) == pytest.approx(scaling.eps_sigma(SIG[r["material"]][2], r["illumination"]))


def test_files_of_experiment_simulate_are_analysed(tmp_path):
    """The runner's own simulated observers (catch and practice trials included) through analyze."""
    from experiment import cli as ecli
    mpath = tmp_path / "m.csv"
    Y.make_manifest(mpath, {"alu": SIG["alu"], "wool": SIG["wool"]}, (("sphere", "point"), ("sphere", "grace")),
                    catch=False)
    cfg = tmp_path / "exp.toml"
    cfg.write_text(f'[experiment]\nmanifest = "{mpath}"\ncatch_per_condition = 2\npractice_trials = 2\n'
                   '[simulate]\nparticipants = 4\n')
    assert ecli.main(["simulate", "--config", str(cfg), "--out", str(tmp_path / "res")]) == 0
    files = sorted((tmp_path / "res").glob("*.csv"))
    res = analyze(files, tmp_path / "o", dataclasses.replace(CFG, n_boot=20), figures=False)
    cond = [r for r in res.records if r.group.level == "condition"]
    assert len(cond) == 4 and all(0.0 in r.group.x for r in cond)     # catch trials are the ε = 0 level
    assert all(int(r.group.n[r.group.x == 0][0]) == 4 * 2 for r in cond)
    assert res.predicted and {r["model"] for r in res.predicted} == {"weibull"}
    obs = {r["participant"]: r for r in res.observers}
    assert all(obs[p]["practice"] == 2 * 2 for p in obs if p != "*")  # two per session, left out of the fits


def test_pilot_calls_experiment_simulate_when_a_manifest_exists(tmp_path, capsys):
    from analysis import pilot
    mpath = tmp_path / "m.csv"
    Y.make_manifest(mpath, {"alu": SIG["alu"], "wool": SIG["wool"]}, (("sphere", "point"), ("sphere", "grace")))
    exp = tmp_path / "exp.toml"
    exp.write_text(f'[experiment]\nmanifest = "{mpath}"\n')
    cfg = tmp_path / "config" / "s.toml"
    cfg.parent.mkdir()
    # the materials and ε are only the synthetic pilot's (the weibull one reads the manifest): two
    # of each keep that second pilot, which only has to land in its own folder, small
    cfg.write_text('[output]\ndir = "out"\n[materials]\nnames = ["alu", "wool"]\n[quantize]\neps = [6, 12]\n')
    assert pilot.main(["--config", str(cfg), "--experiment-config", str(exp), "--observers", "2",
                       "--n-boot", "10"]) == 0
    out = capsys.readouterr().out
    assert "experiment simulate --model weibull on" in out
    report = tmp_path / "out" / "pilot" / "weibull" / "analysis" / "report.html"
    assert report.exists()
    # another model's pilot has its own folder: the weibull one is left as it was
    before = report.read_bytes()
    files = sorted((tmp_path / "out" / "pilot" / "weibull" / "results").glob("*.csv"))
    assert pilot.main(["--config", str(cfg), "--experiment-config", str(exp), "--observers", "2",
                       "--n-boot", "10", "--synthetic"]) == 0
    assert report.read_bytes() == before
    assert sorted((tmp_path / "out" / "pilot" / "weibull" / "results").glob("*.csv")) == files
    assert (tmp_path / "out" / "pilot" / "synthetic" / "analysis" / "report.html").exists()


def test_mixed_real_and_simulated_observers_are_named(tmp_path, caplog):
    """analyze warns when real and simulated sessions are pooled, and the report says who is which."""
    import logging
    from fixtures.analysis import set_column
    small = dict(sig={"alu": SIG["alu"]}, scenes=(("sphere", "point"),))    # who is who, not the fits
    m, files = make_study(tmp_path, observers=3, **small)
    human = sorted({f.name.split("_")[0] for f in files})[0]
    for f in files:
        if f.name.startswith(human + "_"):
            set_column(f, "observer", "human")
    caplog.set_level(logging.WARNING, logger="analysis")
    res = analyze(files, tmp_path / "o", dataclasses.replace(CFG, n_boot=0), figures=False)
    warned = [r.getMessage() for r in caplog.records if "mix real and simulated" in r.getMessage()]
    assert len(warned) == 1 and f"human: {human}" in warned[0] and "simulated:weibull: " in warned[0]
    html = (tmp_path / "o" / "report.html").read_text()
    assert f"human (1): {human}" in html and "real and simulated observers are mixed" in html
    assert any("mix real and simulated" in n for n in res.notes)
    # all simulated: no warning
    caplog.clear()
    m2, files2 = make_study(tmp_path / "b", observers=2, **small)
    analyze(files2, tmp_path / "o2", dataclasses.replace(CFG, n_boot=0), figures=False)
    assert not [r for r in caplog.records if "mix real and simulated" in r.getMessage()]


def _thin_condition(files, material, obj, illumination, keep=("S001", (("catch", "no"), ("eps18", "yes")))):
    """Leave one condition two trials: one observer's catch trial ("no") and ε = 18 ("yes"), the data of
    ``fit([0, 18], [0, 1], [1, 1])``; every other trial of the condition is removed from the files."""
    import csv
    who, answers = keep
    for f in files:
        with open(f, newline="") as fh:
            rows = list(csv.DictReader(fh))
        cols = list(rows[0])
        out = []
        for r in rows:
            if (r["material"], r["object"], r["illumination"]) == (material, obj, illumination):
                tag = r["stimulus_id"].rsplit("-", 1)[1]
                if r["participant"] != who or tag not in dict(answers):
                    continue
                r.update(response=dict(answers)[tag], timed_out="0", rt=r["rt"] or "1.0")
            out.append(r)
        with open(f, "w", newline="") as fh:
            w = csv.DictWriter(fh, cols, lineterminator="\n")
            w.writeheader()
            w.writerows(out)


def test_a_too_thin_fit_is_reported_with_its_flag_and_kept_out_of_s(tmp_path):
    """Item 11/12: a condition left with two trials is fitted and shown (fits, thresholds, Table 3, report,
    log) as too thin, and its ε̂ never enters s; scaling.json records per sample the ε̂ used and the flags."""
    m, files = make_study(tmp_path, scenes=(("sphere", "point"), ("sphere", "grace")), observers=4)
    _thin_condition(files, "wool", "sphere", "grace")
    res = analyze(files, tmp_path / "o", dataclasses.replace(CFG, n_boot=30, observer_fits="none"), figures=False)
    rec = res.record("condition", "wool", "sphere", "grace")
    assert rec.ok and rec.too_thin and int(rec.group.n.sum()) == 2          # fitted, and flagged
    out = tmp_path / "o"
    fits = {(r["level"], r["material"], r["illumination"]): r for r in read_rows(out / "fits.csv")}
    assert fits[("condition", "wool", "grace")]["too_thin"] == "1" and "too_thin" in fits[("condition", "wool",
                                                                                          "grace")]["flags"]
    assert fits[("condition", "wool", "point")]["too_thin"] == "0"
    thr = [r for r in read_rows(out / "thresholds.csv") if r["material"] == "wool" and r["level"] == "condition"]
    assert {(r["illumination"], r["too_thin"]) for r in thr} == {("grace", "1"), ("point", "0")}
    assert all(r["eps"] for r in thr if r["illumination"] == "grace")       # the value is still shown
    t3 = {r["material"]: r for r in read_rows(out / "table3.csv")}
    assert t3["wool"]["sphere/grace too_thin"] == "1" and t3["wool"]["sphere/grace"]
    assert t3["wool"]["sphere/point too_thin"] == "0" and t3["alu"]["sphere/grace too_thin"] == "0"
    html = (out / "report.html").read_text()
    assert "t: too thin" in html and re.search(r"<td>[0-9.]+( [bea])? t</td>", html)
    log = (out / "analysis.log").read_text()
    assert "wool / sphere / grace is too thin (2 level(s), need >= 3; 2 trial(s), need >= 6)" in log
    # s(grace) is the least-squares s of the other two materials only
    rows = {(r["material"], r["illumination"]): r for r in res.section7.rows}
    assert rows[("wool", "grace")]["too_thin"] and math.isnan(rows[("wool", "grace")]["eps_hat_input"])
    used = [rows[(mat, "grace")] for mat in ("alu", "leather_dark")]
    want = sum(r["metric"] * r["eps_hat_input"] for r in used) / sum(r["metric"] ** 2 for r in used)
    assert res.section7.scaling.s["grace"] == pytest.approx(want)
    sc = json.loads((out / "scaling.json").read_text())
    wool = next(s for s in sc["samples"] if s["material"] == "wool")
    assert wool["eps_used"]["grace"] is None and wool["eps_hat"]["grace"] is not None
    assert "too_thin" in wool["flags"]["grace"] and wool["eps_used"]["point"] == pytest.approx(
        rows[("wool", "point")]["eps_hat_input"])
    assert sc["version"] == 2 and sc["degenerate"] == {}


def test_an_s_on_degenerate_inputs_is_said_and_marked(tmp_path):
    """Item 12: every catch trial under grace answered "yes" often enough that every sphere threshold is
    "below": s(grace) = 0 by the paper's convention, said in the log and the report, and marked degenerate
    in scaling.json, which stimuli refuses to use (tests/stimuli_tests/test_compress_cli.py)."""
    from stimuli.scaling_file import ScalingFileError
    base = Y.pilot_world(SIG)

    def truth(mat, obj, ill):
        w = base(mat, obj, ill)
        return Y.Weibull(w.alpha, w.beta, 0.45, w.lam) if ill == "grace" else w

    # 80 observers: enough catch trials that the data, not γ's prior (which shrinks a high rate), place γ̂
    m, files = make_study(tmp_path, scenes=(("sphere", "point"), ("sphere", "grace")), observers=80, truth=truth)
    res = analyze(files, tmp_path / "o", dataclasses.replace(CFG, n_boot=0, observer_fits="none"), figures=False)
    assert {res.record("condition", mat, "sphere", "grace").threshold(0.25)["status"] for mat in SIG} == {"below"}
    sc = load_scaling(tmp_path / "o" / "scaling.json")
    assert sc.s["grace"] == 0.0 and "'below'" in sc.degenerate["grace"] and "point" not in sc.degenerate
    for text in ((tmp_path / "o" / "analysis.log").read_text(), (tmp_path / "o" / "report.html").read_text()):
        assert "s(grace) = 0 is degenerate" in text
    with pytest.raises(ScalingFileError, match="degenerate"):
        sc.check_not_degenerate()
    sc.check_not_degenerate("point")


def test_one_extrapolated_input_beyond_twice_the_tested_range_makes_s_degenerate():
    """Item 12 on fitted records: an ε̂ of ~70 at a largest tested ε of 9 enters s(point) as it is (the
    paper's convention) and marks it degenerate; a thin fit is left out of it and named in the notes."""
    from analysis import section7 as S7
    from analysis.fitting import fit_group
    from analysis.groups import Group
    from analysis.synthetic import make_manifest
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        manifest = make_manifest(f"{d}/m.csv", SIG, (("sphere", "point"),), eps=(3.0, 6.0, 9.0))
    x, n = np.array([0.0, 3.0, 6.0, 9.0]), np.full(4, 11.0)
    # alu: 100 trials a level, flat at 3 %: the data (not the slope prior) put its threshold far beyond 9
    data = {"alu": (np.array([3, 3, 3, 3.0]), np.full(4, 100.0)), "leather_dark": (np.array([0, 3, 7, 10.0]), n),
            "wool": (np.array([1, 4, 8, 11.0]), n)}
    recs = [fit_group(Group("condition", mat, "sphere", "point", "*", x, k, nk), CFG, n_boot=0)
            for mat, (k, nk) in data.items()]
    alu = recs[0].threshold(0.25)
    assert alu["status"] == "extrapolated" and alu["value"] > 2 * 9
    sec = S7.run(recs, manifest, CFG)
    why = sec.scaling.degenerate["point"]
    assert f"alu: eps_hat {alu['value']:.3g} extrapolated beyond 2 x the largest tested eps (9)" in why
    assert any("s(point)" in note and "degenerate" in note for note in sec.notes)
    sample = {s["material"]: s for s in sec.scaling.extra["samples"]}
    assert sample["alu"]["eps_used"]["point"] == pytest.approx(alu["value"])     # entered as it is
    # a thin replacement for alu: left out, so s rests on sound inputs again
    thin = fit_group(Group("condition", "alu", "sphere", "point", "*", np.array([0.0, 9.0]), np.array([0, 1.0]),
                           np.array([1, 1.0])), CFG, n_boot=0)
    sec = S7.run([thin] + recs[1:], manifest, CFG)
    assert sec.scaling.degenerate == {} and sec.summary.inputs[0, 0] != sec.summary.inputs[0, 0]   # NaN
    assert any("alu / sphere / point: too thin" in note for note in sec.notes)


def test_the_reports_pearson_of_fitted_and_eps_sigma_is_pearsons_r(run):
    """The report's second correlation (fitted ε̂ vs εσ over the conditions, analysis.predictions) against
    scipy.stats.pearsonr on the same pairs, on data where the three correlations differ (a swapped column,
    another coefficient or a wrong filter would not give it)."""
    from scipy.stats import pearsonr
    from analysis import predictions as P
    from analysis import report as H
    root, m, files, res = run
    rows = res.predicted
    pairs = np.array([(r["fitted"], r["eps_sigma"]) for r in rows
                      if math.isfinite(r["fitted"]) and math.isfinite(r["eps_sigma"])])
    assert len(pairs) >= 4
    want = pearsonr(pairs[:, 0], pairs[:, 1]).statistic
    got = P.correlation(rows, "fitted", "eps_sigma")
    assert got == pytest.approx(want, rel=1e-12)
    others = (P.correlation(rows, "fitted", "predicted"), P.correlation(rows, "predicted", "eps_sigma"))
    assert all(abs(want - o) > 0.01 for o in others) and abs(want) < 0.999
    html = (root / "out" / "report.html").read_text()
    assert f"fitted vs εσ {H.fmt(want)}," in html
    # the filter: NaN, inf, None and text are left out pairwise, as pearsonr on the rest
    odd = [{"a": 1.0, "b": 2.0}, {"a": 2.0, "b": 1.0}, {"a": 3.0, "b": 5.0}, {"a": 4.0, "b": 4.5},
           {"a": float("nan"), "b": 9.0}, {"a": 5.0, "b": float("inf")}, {"a": None, "b": 1.0}, {"a": 6.0, "b": "x"}]
    assert P.correlation(odd, "a", "b") == pytest.approx(pearsonr([1, 2, 3, 4], [2, 1, 5, 4.5]).statistic, rel=1e-12)


def test_no_scaling_file_when_no_illumination_has_an_s(tmp_path):
    """Every scaling input too thin: s is null everywhere, which stimuli compress would refuse, so
    analyze writes no scaling.json (and removes an earlier one) and says why."""
    m, files = make_study(tmp_path, scenes=(("sphere", "point"),), observers=3)
    out = tmp_path / "o"
    analyze(files, out, dataclasses.replace(CFG, n_boot=0, observer_fits="none"), figures=False)
    assert (out / "scaling.json").exists()                                  # an earlier, usable one
    for mat in SIG:
        _thin_condition(files, mat, "sphere", "point")
    res = analyze(files, out, dataclasses.replace(CFG, n_boot=0, observer_fits="none"), figures=False)
    assert not (out / "scaling.json").exists()
    said = [n for n in res.notes if n.startswith("scaling.json not written")]
    assert len(said) == 1 and "no usable scaling" in said[0]
    assert "scaling.json not written" in (out / "report.html").read_text()


def test_the_report_shows_the_observer_spread_beside_the_pooled_threshold(run):
    """Issue 15 item 4: per scene, the pooled ε̂25 and the spread of the per-observer ε̂25 side by side, in
    observer_spread.csv and in the report's Table 3 section, with observer_spread's own numbers."""
    from analysis import report as H
    from analysis.observers import observer_spread
    root, m, files, res = run
    spread = observer_spread(res.records)
    csv_rows = read_rows(root / "out" / "observer_spread.csv")
    thr = {(r["level"], r["object"], r["illumination"]): r for r in read_rows(root / "out" / "thresholds.csv")
           if r["p"] == "0.25"}
    html = (root / "out" / "report.html").read_text()
    t3 = html.split("Thresholds ε̂ at ψ = 0.25 (Table 3)", 1)[1].split("<h2>", 1)[0]
    assert spread and len(csv_rows) == len(spread)
    for s, c in zip(spread, csv_rows):
        assert s["level"] == "scene" and s["observers"] == 6
        pooled = thr[("scene", s["object"], s["illumination"])]
        assert c["pooled_status"] == pooled["status"] == s["pooled_status"]
        if pooled["eps"]:
            assert float(c["pooled_eps25"]) == pytest.approx(float(pooled["eps"])) == s["pooled_eps25"]
            assert float(c["pooled_ci95_hi"]) == pytest.approx(float(pooled["ci95_hi"]))
        for k in ("median", "iqr", "sd"):
            assert float(c[k]) == pytest.approx(s[k])
        cells = "".join(f"<td>{H.fmt(s[k])}</td>" for k in ("object", "illumination", "pooled_eps25",
                                                             "pooled_status"))
        assert cells in t3
        row = t3.split(cells, 1)[1].split("</tr>", 1)[0]
        assert all(f"<td>{H.fmt(s[k])}</td>" in row for k in ("median", "q25", "q75", "iqr", "sd"))
