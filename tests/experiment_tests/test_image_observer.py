"""experiment.observers.image: the simulated participant who answers from the images."""
import dataclasses
import tomllib
from types import SimpleNamespace

import numpy as np
import pytest

from experiment.observers.image import (DEFAULT_OBSERVER_CONFIG, DisplayConfig, ImageObserverModel,
                                        ObserverConfig, observer_config)
from stimuli.configfile import ConfigError, load_toml
from experiment.config import load_experiment_config
from stimuli.manifest import read_manifest
from fixtures.pairs import write_synthetic_manifest


@pytest.fixture(scope="module")
def manifest(tmp_path_factory):
    return write_synthetic_manifest(tmp_path_factory.mktemp("stim"), size=40, materials=["cloth", "leather"],
                                    objects=["sphere", "bunny"], eps=(3.0, 9.0, 18.0))


@pytest.fixture
def cfg(tmp_path):
    return ObserverConfig(display=DisplayConfig(screen_width_px=400), cache_dir=str(tmp_path / "cache"))


def test_default_config_file_loads_and_describes_the_paper_display():
    c = observer_config()
    assert c.source == str(DEFAULT_OBSERVER_CONFIG)
    assert c.display.display().ppd() == pytest.approx(61.9, abs=0.05)
    assert c.metric.name == "scielab" and c.metric.pooling == "minkowski"
    assert c.resolve(c.cache_dir).parts[-2:] == ("cache", "difference")


def test_config_errors_name_the_key(tmp_path):
    p = tmp_path / "o.toml"
    p.write_text("[population]\nguess = 0.7\n")
    with pytest.raises(ConfigError, match="population.guess"):
        load_toml(ObserverConfig, p)
    p.write_text("[metric]\npooling = \"max\"\n")
    with pytest.raises(ConfigError, match="metric.pooling"):
        load_toml(ObserverConfig, p)
    p.write_text("[population]\nguess = 0.5\nlapse = 0.5\n")
    with pytest.raises(ConfigError, match="less than 1"):
        load_toml(ObserverConfig, p)


def test_display_geometry_comes_from_an_experiment_config(tmp_path):
    """The display is set once, in the experiment config: the observer's TOML names that file,
    an experiment config object gives its own, and a [display] in the observer's TOML is refused."""
    root = tmp_path / "lab"
    (root / "config").mkdir(parents=True)
    (root / "config" / "experiment.toml").write_text(
        "[display]\nviewing_distance_m = 0.45\ngamma = 2.0\nwidth_px = 1600\n")
    obs = root / "config" / "observer.toml"
    obs.write_text('experiment_config = "config/experiment.toml"\n')
    c = observer_config(obs)
    assert c.display.viewing_distance_m == 0.45 and c.display.gamma == 2.0
    assert c.metric_params().ppd == pytest.approx(61.9 / 2, abs=0.05)     # half the distance: half the px/deg
    exp = load_experiment_config(root / "config" / "experiment.toml")
    exp = dataclasses.replace(exp, simulate=dataclasses.replace(exp.simulate, observer_config=str(obs)))
    assert observer_config(exp).display == c.display
    obs.write_text('experiment_config = "config/experiment.toml"\n[display]\nviewing_distance_m = 0.9\n')
    with pytest.raises(ConfigError, match=r"observer.toml: display: the display is set in one place"):
        observer_config(obs)
    obs.write_text('experiment_config = "config/none.toml"\n')
    with pytest.raises(ConfigError, match="experiment_config: .*none.toml does not exist"):
        observer_config(obs)
    own = observer_config(None)
    assert observer_config(SimpleNamespace(image_observer=own)) is own


def test_the_shipped_observer_looks_at_the_shipped_experiment_display():
    from experiment.config import DEFAULT_EXPERIMENT_CONFIG
    assert "display" not in tomllib.loads(DEFAULT_OBSERVER_CONFIG.read_text())
    d = load_experiment_config(DEFAULT_EXPERIMENT_CONFIG).display
    assert observer_config().display == DisplayConfig(d.viewing_distance_m, d.screen_width_cm, d.width_px, d.gamma)


def test_identical_pair_gives_the_guess_rate_exactly(manifest, cfg):
    rows = read_manifest(manifest)
    model = ImageObserverModel(cfg, manifest, rows)
    catch = [r for r in rows if r["pair_kind"] == "identical"]
    assert catch
    for obs in model.draw_observers(20, np.random.default_rng(1)):
        for r in catch:
            assert model.difference(r) == 0.0
            assert obs.p_yes(r) == cfg.population.guess


def test_p_yes_rises_with_eps_and_stays_between_guess_and_one_minus_lapse(manifest, cfg):
    rows = read_manifest(manifest)
    model = ImageObserverModel(cfg.with_constants(alpha_median=3.0), manifest, rows)
    pop = model.cfg.population
    obs = model.draw_observers(5, np.random.default_rng(2))
    for cond in {(r["material"], r["object"]) for r in rows}:
        sel = sorted((r for r in rows if (r["material"], r["object"]) == cond), key=lambda r: r["eps"])
        d = [model.difference(r) for r in sel]
        assert d[0] == 0.0 and np.all(np.diff(d) > 0), (cond, d)
        for o in obs:
            p = [o.p_yes(r) for r in sel]
            assert np.all(np.diff(p) >= 0) and p[-1] > p[1] > p[0]
            assert all(pop.guess <= v <= 1 - pop.lapse for v in p)
        e = [model.expected_p_yes(r) for r in sel]
        assert e[0] == pytest.approx(pop.guess) and np.all(np.diff(e) > 0)


def test_sensitivities_are_log_normal_and_reproducible(manifest, cfg):
    model = ImageObserverModel(cfg, manifest, [])
    a = np.array([o.alpha for o in model.draw_observers(20000, np.random.default_rng(3))])
    assert np.median(a) == pytest.approx(cfg.population.alpha_median, rel=0.02)
    assert np.log(a).std() == pytest.approx(cfg.population.alpha_log_sd, rel=0.03)
    o1 = model.draw_observers(11, np.random.default_rng(5))
    o2 = model.draw_observers(11, np.random.default_rng(5))
    assert [o.alpha for o in o1] == [o.alpha for o in o2]
    # more sensitive observers (smaller alpha) say yes more often
    rows = [r for r in read_manifest(manifest) if r["pair_kind"] == "reduction"]
    lo, hi = min(o1, key=lambda o: o.alpha), max(o1, key=lambda o: o.alpha)
    assert all(lo.p_yes(r) >= hi.p_yes(r) for r in rows)


def test_many_observers_cost_one_comparison_per_pair(manifest, cfg):
    rows = read_manifest(manifest)
    model = ImageObserverModel(cfg, manifest, rows)
    distinct = {(r["reference_sha256"], r["test_sha256"]) for r in rows if r["pair_kind"] != "identical"}
    assert model.cache.computed == len(distinct)
    rng = np.random.default_rng(0)
    answers = [[rng.random() < o.p_yes(r) for r in rows] for o in model.draw_observers(11, rng)]
    assert model.cache.computed == len(distinct) and len(answers) == 11
    # a second model (a second simulated run) compares nothing
    again = ImageObserverModel(cfg, manifest, rows)
    assert again.cache.computed == 0
    assert {k: again.difference(r) for k, r in ((r["stimulus_id"], r) for r in rows)} == \
           {r["stimulus_id"]: model.difference(r) for r in rows}


def test_rows_not_given_up_front_are_computed_on_demand(manifest, cfg):
    rows = read_manifest(manifest)
    lazy = ImageObserverModel(cfg, manifest, [])
    full = ImageObserverModel(cfg, manifest, rows)
    r = next(r for r in rows if r["pair_kind"] == "reduction")
    assert lazy.difference(r) == full.difference(r)
    with pytest.raises(KeyError):
        ImageObserverModel(cfg, None, []).difference(r)


def test_flip_metric_option(manifest, cfg):
    pytest.importorskip("flip_evaluator")
    rows = [r for r in read_manifest(manifest) if r["material"] == "cloth" and r["object"] == "sphere"]
    c = dataclasses.replace(cfg, metric=dataclasses.replace(cfg.metric, name="flip"))
    model = ImageObserverModel(c, manifest, rows)
    d = [model.difference(r) for r in sorted(rows, key=lambda r: r["eps"])]
    assert d[0] == 0.0 and np.all(np.diff(d) > 0)


def test_predicted_thresholds_per_condition(manifest, cfg):
    rows = read_manifest(manifest)
    model = ImageObserverModel(cfg.with_constants(alpha_median=1.0), manifest, rows)
    pred = model.predicted_thresholds()
    assert set(pred) == {(r["material"], r["object"], r["illumination"]) for r in rows}
    assert all(v > 0 and s in ("ok", "extrapolated", "above") for v, s in pred.values())
    # a less sensitive population needs more degradation
    dull = ImageObserverModel(cfg.with_constants(alpha_median=2.0), manifest, rows).predicted_thresholds()
    assert all(dull[k][0] > pred[k][0] for k in pred)
