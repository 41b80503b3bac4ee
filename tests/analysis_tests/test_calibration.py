"""analysis.calibration: the observer's free constants fitted to 25 % thresholds (Table 3)."""
import dataclasses
import math

import numpy as np
import pytest

from stimuli.manifest import read_manifest
from experiment.observers import calibration_model as M
from experiment.observers.image import DisplayConfig, ImageObserverModel, ObserverConfig

from analysis import calibration as C
from fixtures.pairs import write_synthetic_manifest


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("cal")
    manifest = write_synthetic_manifest(root / "stim", size=48, illuminations=("point", "grace"))
    cfg = ObserverConfig(display=DisplayConfig(screen_width_px=400), cache_dir=str(root / "cache"))
    rows = read_manifest(manifest)
    model = ImageObserverModel(cfg, manifest, rows)
    return manifest, cfg, rows, M.condition_curves(rows, model.summaries)


def test_table3_data_file():
    assert C.TABLE3_PATH.is_file() and C.TABLE3_PATH.parent.name == "paper_data"
    t = C.load_table3()
    assert len(t) == 40                                     # 8 materials x 5 object/illumination columns
    assert t[("alu", "bunny", "grassplain")] == (25.4, "extrapolated")
    assert t[("leather_light", "sphere", "point")] == (0.0, "below")
    assert t[("wood_dark", "sphere", "point")] == (1.7, "ok")
    assert t[("impalla", "tablecloth", "grassplain")] == (11.5, "ok")
    avg = C.load_table3(include_average=True)
    assert len(avg) == 48 and avg[("alu", "sphere", "average")][0] == 13.1


def test_calibration_recovers_known_constants(setup):
    _, cfg, _, curves = setup
    true = dataclasses.replace(M.Constants.from_config(cfg), alpha_median=1.3, p=3.0)
    targets = M.predict_thresholds(curves, true)
    assert len(targets) == 18 and all(s == "ok" for _, s in targets.values())
    spread = [v for v, _ in targets.values()]
    assert max(spread) > 1.8 * min(spread)                  # the conditions differ
    start = M.Constants.from_config(cfg)                    # alpha 2, p 4: away from the truth
    cal = C.calibrate(curves, targets, start)
    assert cal.constants.alpha_median == pytest.approx(1.3, rel=1e-3)
    assert cal.constants.p == pytest.approx(3.0, rel=1e-3)
    assert cal.rmse < 1e-3
    # with 5 % noise on the targets (Table 3 has wide intervals) the constants stay close
    rng = np.random.default_rng(0)
    noisy = {k: (v * math.exp(0.05 * rng.standard_normal()), s) for k, (v, s) in targets.items()}
    cal2 = C.calibrate(curves, noisy, start)
    assert cal2.constants.alpha_median == pytest.approx(1.3, rel=0.1)
    assert cal2.constants.p == pytest.approx(3.0, rel=0.2)
    assert all(0 < v < 0.5 for v in cal2.se_log.values())
    assert "alpha_median" in cal2.report() and "p = " in cal2.toml()
    # an object ordering the model reproduces shows in the object check
    oc = cal.object_check("point")
    assert oc["bunny"][1] > oc["sphere"][1]


def test_unidentified_constants_are_refused(setup):
    _, cfg, _, curves = setup
    targets = M.predict_thresholds(curves, M.Constants.from_config(cfg))
    with pytest.raises(ValueError, match="not identified"):
        C.calibrate(curves, targets, M.Constants.from_config(cfg), free=("alpha_median", "beta"))


def test_percentile_pooling_can_be_calibrated(setup):
    _, cfg, _, curves = setup
    base = dataclasses.replace(M.Constants.from_config(cfg), pooling="percentile")
    true = dataclasses.replace(base, alpha_median=1.1, percentile=95.0)
    targets = M.predict_thresholds(curves, true)
    cal = C.calibrate(curves, targets, base, free=("alpha_median",))
    assert cal.constants.percentile == 99.0 and cal.rmse > 0     # q fixed and wrong: a misfit remains
    cal = C.calibrate(curves, targets, dataclasses.replace(base, percentile=90.0), free=("alpha_median", "percentile"))
    assert cal.constants.alpha_median == pytest.approx(1.1, rel=0.02)


def test_equation_5_on_the_expected_curve_agrees_with_the_exact_inverse(setup):
    _, cfg, _, curves = setup
    c = dataclasses.replace(M.Constants.from_config(cfg), alpha_median=1.3, p=3.0)
    inv = M.predict_thresholds(curves, c)
    fit = C.fit_thresholds(curves, c)
    for k in inv:
        assert fit[k][0] == pytest.approx(inv[k][0], rel=0.15), k


def test_command_line(setup, tmp_path, capsys):
    manifest, cfg, _, curves = setup
    true = dataclasses.replace(M.Constants.from_config(cfg), alpha_median=1.7, p=2.5)
    targets = M.predict_thresholds(curves, true)
    tfile = tmp_path / "targets.csv"
    tfile.write_text("# synthetic\nmaterial,object,illumination,eps_hat,status\n" + "".join(
        f"{m},{o},{i},{v!r},{s}\n" for (m, o, i), (v, s) in targets.items()))
    cfile = tmp_path / "config" / "observer.toml"
    cfile.parent.mkdir()
    (cfile.parent / "experiment.toml").write_text("[display]\nwidth_px = 400\n")
    cfile.write_text(f'cache_dir = "{cfg.cache_dir}"\nexperiment_config = "config/experiment.toml"\n')
    out = tmp_path / "report.txt"
    assert C.main(["--manifest", str(manifest), "--config", str(cfile), "--targets", str(tfile),
                   "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "alpha_median = 1.7" in text and "p = 2.5" in text
    assert out.read_text().startswith("calibrated alpha_median, p on 18 conditions")


def test_table3_cells_carry_the_value_of_their_own_object_and_illumination():
    """The paper's Table 3 reproduced through the fits: each condition's population ψ has its published
    ε̂ (expected counts of 1100 observers, γ = 0.3 for a 'below' cell), every condition and the sphere's pooled
    AVG are fitted, and table3_rows / Section 7 must give back, cell by cell, the value of that cell's own
    (material, object, illumination).  A swap of the object/illumination key anywhere on that path (the
    column names alone do not show it) puts another cell's value, or none, under the key, and fails."""
    from analysis import section7 as S7
    from analysis import tables as T
    from analysis.config import AnalysisConfig
    from analysis.fitting import fit_all
    from analysis.groups import Group, ALL
    from analysis.synthetic import PAPER_EPS, PAPER_SCENES, Weibull
    from experiment.psychometric import psi

    paper = C.load_table3()
    mats = sorted({m for m, _, _ in paper})
    assert {(o, i) for _, o, i in paper} == set(PAPER_SCENES) and len(paper) == len(mats) * len(PAPER_SCENES)
    # the published values tell the scenes apart: for each pair of scenes some material differs by > 20 %
    for a in PAPER_SCENES:
        for b in PAPER_SCENES:
            if a != b:
                assert any(abs(paper[(m, *a)][0] - paper[(m, *b)][0]) > 0.2 * max(paper[(m, *a)][0], 1.0)
                           for m in mats), (a, b)
    x = np.array((0.0,) + PAPER_EPS)
    n = np.full(len(x), 1100.0)

    def counts(value, status):
        w = Weibull(10.0, 2.5, 0.3, 0.03) if status == "below" else Weibull.with_threshold(value, 2.5, 0.05, 0.03)
        return np.round(n * psi(x, w.alpha, w.beta, w.gamma, w.lam))

    k = {key: counts(*v) for key, v in paper.items()}
    groups = [Group("condition", m, o, i, ALL, x, k[(m, o, i)], n) for (m, o, i) in sorted(paper)]
    groups += [Group("material", m, "sphere", ALL, ALL, x, sum(k[(m, "sphere", i)] for i in ("point", "grace",
               "grassplain")), 3 * n) for m in mats]
    cfg = AnalysisConfig(n_boot=0, families=("weibull",), workers=1)
    recs = fit_all(groups, cfg, progress=False)
    rows = {r["material"]: r for r in T.table3_rows(recs)}
    assert sorted(rows) == mats
    for (m, o, i), (value, status) in paper.items():
        cell, st = rows[m][f"{o}/{i}"], rows[m][f"{o}/{i} status"]
        assert st == status, (m, o, i, st)
        assert cell == pytest.approx(value, rel=0.03, abs=0.05), (m, o, i, cell, value)
    avg = {r.group.material: r.threshold(0.25)["value"] for r in recs if r.group.level == "material"}
    assert all(rows[m]["sphere AVG"] == avg[m] for m in mats)
    # Section 7 rows: the sphere's eps_hat per (material, illumination) is that cell's value too
    manifest = [{"material": m, "sigma1": 1.0, "sigma2": 1.0, "sigma3": 4.0 + j, "pair_kind": "reduction",
                 "eps": 3.0, "k": 100, "n_images": 6561} for j, m in enumerate(mats)]
    sec = S7.run(recs, manifest, cfg)
    for r in sec.rows:
        if r["illumination"] != "average":
            assert r["eps_hat"] == pytest.approx(paper[(r["material"], "sphere", r["illumination"])][0],
                                                 rel=0.03, abs=0.05), r
