"""analysis.scaling: R of σ1–σ3 with ε̂, least-squares s, capped εσ and the validation comparison."""
import math

import numpy as np
import pytest

from analysis import scaling as S

NAMES = ("alu", "corduroy", "fabric", "leather_d", "leather_l", "impalla", "wood", "wool")
# Table 3 of the paper: point, grace, grass and AVG for the sphere.
T3 = np.array([[5.5, 17.9, 16.0], [6.0, 9.8, 9.0], [8.6, 4.7, 5.4], [2.5, 5.6, 2.9],
               [0.0, 5.3, 5.5], [4.0, 11.2, 9.8], [1.7, 4.8, 7.2], [5.5, 6.1, 7.1]])
T3_AVG = np.array([13.1, 7.6, 5.9, 3.2, 2.5, 8.2, 4.2, 6.0])


def test_pearson_matches_numpy():
    rng = np.random.default_rng(0)
    x, y = rng.random(20), rng.random(20)
    assert S.pearson(x, y) == pytest.approx(np.corrcoef(x, y)[0, 1], rel=1e-12)
    assert S.pearson([1, 2, np.nan, 4], [2, 4, 5, 8]) == pytest.approx(1.0)
    assert math.isnan(S.pearson([1, 2], [3, 4]))
    assert math.isnan(S.pearson([1, 1, 1], [3, 4, 5]))


def test_correlations_and_leave_out():
    s3 = T3_AVG * 1.3 + np.array([0, .1, -.1, .2, -.2, .1, 0, -.1])
    s3[0] = 2.0                                                   # alu: an outlier in σ3
    sig = np.column_stack([np.linspace(1, 8, 8), T3_AVG ** 0.5, s3])
    c = S.correlations(sig, T3_AVG, NAMES)
    c2 = S.correlations(sig, T3_AVG, NAMES, leave_out=["alu"])
    assert set(c.R) == {"sigma1", "sigma2", "sigma3"}
    assert c2["sigma3"] > 0.99 > c["sigma3"]
    assert "alu" not in c2.used and len(c2.used) == 7 and c2.best == "sigma3"
    d = S.correlations({"sigma3": s3}, T3_AVG, NAMES)
    assert d["sigma3"] == pytest.approx(c["sigma3"])
    with pytest.raises(ValueError):
        S.correlations(sig, T3_AVG, NAMES, leave_out=["nonesuch"])
    with pytest.raises(ValueError):
        S.correlations(sig, T3_AVG, leave_out=["alu"])


def test_threshold_inputs_conventions():
    v = np.array([0.0, 5.0, np.inf, 25.4, np.nan])
    st = np.array(["below", "ok", "above", "extrapolated", "undefined"])
    out = S.threshold_inputs(v, st)
    assert out[0] == 0.0 and out[1] == 5.0 and math.isnan(out[2]) and out[3] == 25.4 and math.isnan(out[4])
    out = S.threshold_inputs(v, st, drop_flagged=True)
    assert np.isnan(out[[0, 2, 3, 4]]).all() and out[1] == 5.0


def test_mean_over_illuminations_and_table3_avg_is_not_a_mean():
    m = S.mean_over_illuminations(T3)
    assert m[0] == pytest.approx(13.133, abs=1e-3)
    # Table 3's AVG is below the column mean for every sample: a pooled fit, not a mean.
    assert np.all(T3_AVG <= m + 0.05)
    st = np.full(T3.shape, "ok", dtype=object)
    st[4, 0] = "below"
    st[0, 1] = "above"
    m = S.mean_over_illuminations(T3, st)
    assert math.isnan(m[0]) and m[4] == pytest.approx((0 + 5.3 + 5.5) / 3)
    m = S.mean_over_illuminations(T3, st, drop_flagged=True)
    assert m[0] == pytest.approx((5.5 + 16.0) / 2) and m[4] == pytest.approx((5.3 + 5.5) / 2)


def test_least_squares_scaling_per_illumination():
    s3 = np.array([4.0, 6.0, 2.5, 1.0, 3.0, 8.0, 2.0, 5.0])
    s_true = np.array([0.8, 1.6, 1.5])
    eps = np.outer(s3, s_true)
    assert np.allclose(S.fit_scaling(s3, eps), s_true)
    rng = np.random.default_rng(1)
    e = s3 * 1.2 + rng.normal(0, 0.3, 8)
    s = S.fit_scaling(s3, e)
    assert s == pytest.approx(np.linalg.lstsq(s3[:, None], e, rcond=None)[0][0], rel=1e-12)
    d = S.fit_scaling(s3, {"point": eps[:, 0], "grace": eps[:, 1]})
    assert d["point"] == pytest.approx(0.8) and d["grace"] == pytest.approx(1.6)
    e2 = e.copy()
    e2[0] = np.nan                                                # an "above": left out of its column
    mask = np.arange(8) > 0
    assert S.fit_scaling(s3, e2) == pytest.approx(np.sum(s3[mask] * e[mask]) / np.sum(s3[mask] ** 2))
    lo = S.fit_scaling(s3, e, NAMES, leave_out=["alu"])
    assert lo == pytest.approx(np.sum(s3[1:] * e[1:]) / np.sum(s3[1:] ** 2))


def test_predict_is_capped():
    e = S.predict_threshold([2.0, 10.0], 0.9)
    assert list(e) == [1.8, 6.0]
    assert list(S.predict_threshold([2.0, 10.0], 0.9, cap=None)) == [1.8, 9.0]
    assert S.predict_threshold([2.0, 10.0], 0.9, cap=8.0)[1] == 8.0
    grid = S.predict_threshold([1.0, 2.0, 3.0], np.array([1.0, 2.5]))
    assert grid.shape == (3, 2) and grid[2, 1] == 6.0


def test_validation_conservative_per_sample():
    v = S.validate([2.0, 4.0, 10.0, 3.0, 5.0], [3.0, 3.0, 7.0, 0.0, np.nan], 1.0,
                   statuses=["ok", "ok", "extrapolated", "below", "undefined"], names=list("abcde"))
    assert list(v.conservative[:4]) == [True, False, True, False]
    assert list(v.valid) == [True, True, True, True, False]
    assert v.n_conservative == 2 and v.fraction_conservative == 0.5
    assert v.predicted[2] == 6.0 and v.difference[0] == pytest.approx(1.0)
    rows = v.rows()
    assert rows[4]["conservative"] is None and rows[0]["sample"] == "a"
    above = S.validate([3.0], [np.inf], 1.0, statuses=["above"])
    assert above.conservative[0] and above.valid[0]


def test_scaling_summary_end_to_end():
    s3 = np.array([4.0, 6.0, 2.5, 1.0, 3.0, 8.0, 2.0, 5.0])
    sig = np.column_stack([s3 * 3 + 1, s3 * 2, s3])
    st = np.full(T3.shape, "ok", dtype=object)
    st[4, 0] = "below"
    r = S.scaling_summary(NAMES, sig, T3, st, ["point", "grace", "grass"], eps_avg=T3_AVG, leave_out=["alu"])
    assert r.s.shape == (3,) and r.eps_sigma.shape == (8, 3)
    assert np.all(r.eps_sigma <= 6.0) and np.allclose(r.eps_sigma_mean, r.eps_sigma.mean(axis=1))
    keep = np.arange(8) > 0
    assert r.s[0] == pytest.approx(np.sum(s3[keep] * T3[keep, 0]) / np.sum(s3[keep] ** 2))
    assert r.correlations.used == NAMES[1:]
    assert r.conservative.shape == (8, 3) and r.illuminations == ("point", "grace", "grass")


# ----------------------------------------------------------------------------- one εσ, one scaling file


def test_predict_threshold_is_the_one_eps_sigma():
    from stimuli.scaling_file import eps_sigma
    s3, s = np.array([1.0, 4.0, 30.0]), np.array([0.3, 0.9])
    assert np.array_equal(S.predict_threshold(s3, s), eps_sigma(s[None, :], s3[:, None]))
    assert S.predict_threshold(30.0, 0.9) == eps_sigma(0.9, 30.0) == 6.0
    assert S.predict_threshold(30.0, 0.9, cap=None) == eps_sigma(0.9, 30.0, None)


def test_one_scaling_module_and_cap():
    from pathlib import Path

    import analysis
    from analysis.config import AnalysisConfig
    from stimuli.scaling_file import DEFAULT_CAP, SIGMA_UNITS
    assert not (Path(analysis.__file__).parent / "scalingfile.py").exists()  # the analysis' own reader is gone
    assert AnalysisConfig().cap == DEFAULT_CAP and AnalysisConfig().sigma_units in SIGMA_UNITS


@pytest.mark.parametrize("units", ["sd", "variance"])
def test_a_file_without_cap_gives_one_eps_sigma_on_every_path(tmp_path, units):
    """``analyze --scaling`` (Section 8 rows), ``stimuli compress --scaling`` and the file's own
    ``eps_sigma`` read one file without ``cap`` the same way: capped at DEFAULT_CAP."""
    import json

    from stimuli.compression.pipeline import threshold_of
    from stimuli.scaling_file import DEFAULT_CAP, load_scaling, sigma_metric
    s = {"point": 0.5, "grace": 0.02}
    p = tmp_path / "scaling.json"
    p.write_text(json.dumps({"format": "btf-reduction-scaling", "version": 1, "metric_units": units, "s": s}))
    sc = load_scaling(p)
    assert sc.cap == DEFAULT_CAP
    rule = threshold_of(None, scaling=str(p), illumination="point")
    for sigma3 in (400.0, 1.0):
        m = sigma_metric(sigma3, units)
        want = min(0.5 * m, DEFAULT_CAP)
        via_section7 = float(S.predict_threshold(m, sc.s["point"], sc.cap))     # analysis.section7's path
        via_validate = float(S.validate([m], [1.0], sc.s["point"], sc.cap).predicted[0])
        assert sc.eps_sigma(sigma3, "point") == via_section7 == via_validate == rule.of(sigma3)[0] == want
    assert sc.eps_sigma(400.0, "point") == DEFAULT_CAP


def test_predictions_correlation_is_pearson():
    from analysis.predictions import correlation
    rng = np.random.default_rng(1)
    x, y = rng.random(12), rng.random(12)
    rows = [{"a": float(a), "b": float(b)} for a, b in zip(x, y)]
    rows += [{"a": float("nan"), "b": 1.0}, {"a": "", "b": 2.0}, {"a": None, "b": 3.0}]   # not numbers: left out
    assert correlation(rows, "a", "b") == S.pearson(x, y)
    assert math.isnan(correlation(rows[:2], "a", "b")) and math.isnan(correlation([], "a", "b"))


def test_too_thin_thresholds_never_enter_whatever_their_status():
    v = np.array([0.0, 5.0, 25.4, 3.0])
    st = np.array(["below", "ok", "extrapolated", "ok"], dtype=object)
    thin = np.array([False, True, False, False])
    out = S.threshold_inputs(v, st, excluded=thin)
    assert out[0] == 0.0 and math.isnan(out[1]) and out[2] == 25.4 and out[3] == 3.0
    assert math.isnan(S.threshold_inputs(v, None, excluded=thin)[1])
    with pytest.raises(ValueError, match="excluded"):
        S.threshold_inputs(v, st, excluded=[True])
    # in the summary: a thin fit is out of R and s, the rest as before
    s3 = np.array([4.0, 6.0, 2.5, 5.0])
    e = np.outer(s3, [0.8, 1.2])
    e[1, 0] = 40.0                                                # a wild value from a thin fit
    thin2 = np.zeros(e.shape, bool)
    thin2[1, 0] = True
    summ = S.scaling_summary(NAMES[:4], np.column_stack([s3, s3, s3]), e, np.full(e.shape, "ok", object),
                             too_thin=thin2)
    assert summ.s == pytest.approx([0.8, 1.2]) and math.isnan(summ.inputs[1, 0]) and summ.inputs[1, 1] == pytest.approx(7.2)
    assert math.isnan(summ.eps_avg[1])                          # its mean over illuminations is unknown too
    assert summ.degenerate == ("", "")


def test_degenerate_inputs_are_named():
    names = ["a", "b", "c"]
    assert S.degenerate_reason([0.0, 0.0, 0.0], ["below"] * 3) == \
        "every input (3) is 'below' and enters as 0, so s = 0"
    assert S.degenerate_reason([0.0, 4.0, 0.0], ["below", "ok", "below"]) == ""
    assert S.degenerate_reason([0.0, np.nan, 0.0], ["below", "ok", "below"]) != ""    # only what entered counts
    why = S.degenerate_reason([358.0, 4.0, 19.0], ["extrapolated", "ok", "extrapolated"], [9.0, 9.0, 18.0], names)
    assert why == "a: eps_hat 358 extrapolated beyond 2 x the largest tested eps (9)"  # 19 < 2 x 18 is not
    assert S.degenerate_reason([np.nan] * 3, ["below"] * 3) == ""                    # no s at all: not degenerate
    assert S.EXTRAPOLATION_LIMIT == 2.0
    # leave_out: a left-out sample's input does not enter, so it cannot make s degenerate
    summ = S.scaling_summary(names, np.ones((3, 3)), np.array([[358.0], [4.0], [5.0]]),
                             np.array([["extrapolated"], ["ok"], ["ok"]], object), x_max=np.full((3, 1), 9.0))
    assert "a: eps_hat 358" in summ.degenerate[0]
    summ = S.scaling_summary(names, np.ones((3, 3)), np.array([[358.0], [4.0], [5.0]]),
                             np.array([["extrapolated"], ["ok"], ["ok"]], object), leave_out=["a"],
                             x_max=np.full((3, 1), 9.0))
    assert summ.degenerate == ("",) and math.isnan(summ.inputs[0, 0]) and summ.s[0] == pytest.approx(4.5)
