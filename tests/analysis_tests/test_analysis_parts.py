"""The small parts of ``analyze``: kA, σ per material, config, observers, groups, the worker pool."""
import math

import numpy as np
import pytest

from analysis import section7 as S7
from analysis import synthetic as Y
from analysis.config import AnalysisConfig, load_analysis_config
from analysis.data import load
from analysis.fitting import fit_group
from analysis.groups import build_groups
from analysis.observers import observer_spread, observer_summary
from analysis.parallel import run_jobs
from fixtures.analysis import make_study
from stimuli.configfile import ConfigError


def test_k_at_interpolates_the_manifest_k(tmp_path):
    rows = Y.make_manifest(tmp_path / "m.csv", {"alu": (1.0, 1.0, 64.0)}, (("sphere", "point"),), (3.0, 6.0, 9.0))
    e, k = S7.k_table(rows, "alu")
    assert list(e) == [0.0, 3.0, 6.0, 9.0] and k[0] == 6561 and np.all(np.diff(k) < 0)
    assert S7.k_at(4.5, rows, "alu") == pytest.approx((k[1] + k[2]) / 2)
    assert S7.k_at(3.0, rows, "alu") == k[1]
    assert math.isnan(S7.k_at(9.5, rows, "alu")) and math.isnan(S7.k_at(float("nan"), rows, "alu"))


def test_material_sigmas_must_agree(tmp_path):
    rows = Y.make_manifest(tmp_path / "m.csv", {"alu": (1.0, 2.0, 3.0)}, (("sphere", "point"),), (3.0,))
    assert S7.material_sigmas(rows) == {"alu": (1.0, 2.0, 3.0)}
    rows[1] = dict(rows[1], sigma3=4.0)
    with pytest.raises(S7.ScalingInputError, match="manifest row 2: material 'alu'"):
        S7.material_sigmas(rows)


def test_analysis_config_table(tmp_path):
    p = tmp_path / "a.toml"
    p.write_text('[analysis]\nn_boot = 50\nfamilies = ["weibull"]\nleave_out = ["alu"]\n')
    c = load_analysis_config(p)
    assert c.n_boot == 50 and c.families == ("weibull",) and c.leave_out == ("alu",) and c.cap == 6.0
    assert load_analysis_config(None) == AnalysisConfig()          # config/analysis.toml holds the defaults
    for text, needle in (("[analysis]\nfamily = 'probit'\n", "analysis.family: expected one of"),
                         ("[analysis]\ncap = 0\n", "analysis.cap"),
                         ("[analysis]\nn_boot = -1\n", "analysis.n_boot"),
                         ("[render]\nx = 1\n", "render: unknown key")):
        p.write_text(text)
        with pytest.raises(ConfigError, match=needle):
            load_analysis_config(p)


def test_groups_pool_conditions_as_the_paper(tmp_path):
    m, files = make_study(tmp_path, observers=2)
    ds = load(files)
    gs = build_groups(ds.trials, "sphere", "both")
    by = {}
    for g in gs:
        by.setdefault(g.level, []).append(g)
    assert len(by["condition"]) == 9 and len(by["scene"]) == 3 and len(by["material"]) == 3
    assert len(by["observer-scene"]) == 2 * 3 and len(by["observer-condition"]) == 2 * 9
    scene = [g for g in by["scene"] if (g.object, g.illumination) == ("sphere", "point")][0]
    parts = [g for g in by["condition"] if (g.object, g.illumination) == ("sphere", "point")]
    assert np.array_equal(scene.n, sum(g.n for g in parts)) and np.array_equal(scene.k, sum(g.k for g in parts))
    mat = [g for g in by["material"] if g.material == "alu"][0]
    parts = [g for g in by["condition"] if g.material == "alu" and g.object == "sphere"]
    assert mat.n.sum() == sum(g.n.sum() for g in parts)
    assert 0.0 in scene.x                                              # the catch trials are the ε = 0 level
    # every group keeps each observer's counts at its levels, for the bootstrap's between-observer part
    for g in gs:
        assert g.obs_k.shape == g.obs_n.shape == (1 if g.level.startswith("observer") else 2, len(g.x))
        assert np.array_equal(g.obs_k.sum(0), g.k) and np.array_equal(g.obs_n.sum(0), g.n)


def test_fit_group_family_choice_and_degenerate(tmp_path):
    m, files = make_study(tmp_path, observers=30, scenes=(("sphere", "point"),))
    g = [g for g in build_groups(load(files).trials, observer_fits="none") if g.level == "condition"][0]
    rec = fit_group(g, AnalysisConfig(n_boot=50, family="best"))
    assert rec.family == rec.best_family and rec.aic[rec.family] == min(rec.aic.values())
    rec = fit_group(g, AnalysisConfig(n_boot=0, families=("gumbel",)))         # reported family is fitted too
    assert rec.family == "weibull" and set(rec.aic) == {"weibull", "gumbel"} and math.isnan(rec.p_deviance)
    zero = type(g)("condition", "a", "b", "c", "*", g.x, np.zeros_like(g.k), g.n)
    rec = fit_group(zero, AnalysisConfig(n_boot=50))
    assert not rec.ok and "no variation" in rec.reason and rec.threshold(0.25)["status"] == "undefined"


def test_observer_summary_rates_and_spread(tmp_path):
    m, files = make_study(tmp_path, observers=3, timeout_s=3.0)
    ds = load(files)
    rows = observer_summary(ds.trials, ds.participants)
    t = ds.trials
    one = [r for r in rows if r["participant"] == "S002"][0]
    sel = t.participant == "S002"
    assert one["trials"] == sel.sum() and one["timeout_rate"] == pytest.approx(t.timed_out[sel].mean())
    assert one["rt_median"] == pytest.approx(np.nanmedian(t.rt[sel]))
    assert one["false_alarm_rate"] == pytest.approx(t.yes[sel & (t.trial_type == "catch")].mean())
    assert rows[-1]["participant"] == "*" and rows[-1]["trials"] == len(t)
    cfg = AnalysisConfig(n_boot=0)
    recs = [fit_group(g, cfg, 0) for g in build_groups(t, observer_fits="scene") if g.level == "observer-scene"]
    sp = observer_spread(recs)
    assert len(sp) == 3 and all(r["observers"] == 3 for r in sp)
    for r in sp:
        assert r["n_values"] + r["n_above"] + r["n_undefined"] == 3


def test_observer_spread_per_condition_sits_beside_the_pooled_condition_fit(tmp_path):
    """Issue 15 item 4: with per-observer condition fits, each condition's row carries the pooled ε̂25."""
    m, files = make_study(tmp_path, observers=3)
    t = load(files).trials
    cfg = AnalysisConfig(n_boot=0)
    groups = [g for g in build_groups(t, observer_fits="condition") if g.level in ("condition", "observer-condition")]
    recs = [fit_group(g, cfg, 0) for g in groups]
    pooled = {(r.group.material, r.group.object, r.group.illumination): r.threshold(0.25) for r in recs
              if r.group.level == "condition"}
    sp = observer_spread(recs)
    assert len(sp) == len(pooled) and all(r["level"] == "condition" and r["observers"] == 3 for r in sp)
    for r in sp:
        p = pooled[(r["material"], r["object"], r["illumination"])]
        assert r["pooled_status"] == p["status"]
        assert r["pooled_eps25"] == p["value"] or (math.isnan(r["pooled_eps25"]) and math.isnan(p["value"]))
    # without the pooled records the columns are there, empty
    assert all(math.isnan(r["pooled_eps25"]) and r["pooled_status"] == "undefined"
               for r in observer_spread([r for r in recs if r.group.level != "condition"]))


def test_jobs_come_back_in_their_order_whoever_ran_them():
    """The pool starts the costliest job first and returns the results in the jobs' order; ``meanwhile``
    runs here while the workers work, and only when there are workers."""
    calls = []
    jobs = [-3.0, 1.0, -2.0, 4.0]
    assert run_jobs(abs, jobs, 2, True, costs=[1, 3, 2, 0], meanwhile=lambda: calls.append("pool")) == [3, 1, 2, 4]
    assert run_jobs(abs, jobs, 2, False, meanwhile=lambda: calls.append("here")) == [3, 1, 2, 4]
    assert calls == ["pool"]
