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
