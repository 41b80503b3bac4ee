"""experiment.observers.calibration_model: the population curve, its critical difference and the inverse."""
import dataclasses
import math

import numpy as np
import pytest

from experiment.observers import calibration_model as M
from experiment.observers.image import ObserverConfig
from experiment.psychometric import psi


def test_population_curve():
    pc = lambda d, a=2.0: M.population_p_yes(d, a, 0.3, 3.0, 0.05, 0.02)
    assert pc(0.0) == pytest.approx(0.05, abs=1e-15)
    assert pc(1e6) == pytest.approx(0.98)
    d = np.linspace(0, 10, 50)
    assert np.all(np.diff(pc(d)) > 0)
    # the population curve is flatter than one observer's (sensitivities spread)
    assert pc(4.0) < psi(4.0, 2.0, 3.0, 0.05, 0.02)
    c = M.Constants(2.0, 4.0, 3.0, 0.3, 0.05, 0.02)
    ds = M.critical_difference(c)
    assert pc(ds) == pytest.approx(0.25, abs=1e-9)
    assert M.critical_difference(dataclasses.replace(c, alpha_median=6.0)) == pytest.approx(3 * ds)
    assert M.critical_difference(dataclasses.replace(c, guess=0.3)) == 0.0


def test_invert_curve_is_exact_for_power_laws():
    x = np.array([3.0, 6.0, 9.0, 12.0, 15.0, 18.0])
    d = 0.2 * x ** 1.7
    for e_true in (1.5, 4.0, 10.0, 17.0):
        e, st = M.invert_curve(x, d, 0.2 * e_true ** 1.7)
        assert e == pytest.approx(e_true, rel=1e-12) and st == "ok"
    e, st = M.invert_curve(x, d, 0.2 * 25.0 ** 1.7)
    assert e == pytest.approx(25.0) and st == "extrapolated"
    assert M.invert_curve(x, d, 0.2 * 80.0 ** 1.7) == (math.inf, "above")
    assert M.invert_curve(x, d, 0.0) == (0.0, "below")
    assert M.invert_curve(x, np.zeros(6), 1.0) == (math.inf, "above")


def test_constants_from_an_observer_config():
    cfg = ObserverConfig().with_constants(alpha_median=3.5, p=2.0, guess=0.1)
    c = M.Constants.from_config(cfg)
    assert (c.alpha_median, c.p, c.guess) == (3.5, 2.0, 0.1)
    assert (c.beta, c.alpha_log_sd, c.lapse) == (cfg.population.beta, cfg.population.alpha_log_sd,
                                                 cfg.population.lapse)
    assert (c.pooling, c.percentile) == (cfg.metric.pooling, cfg.metric.percentile)


def test_predicted_thresholds_carry_the_critical_difference_back():
    x = np.array([3.0, 6.0, 9.0])
    curve = M.Curve(x, [[(np.log(np.array([1.0])), np.log(np.array([1.0])), 0.0, 0)] for _ in x])
    c = M.Constants(2.0, 1.0, 3.0, 0.3, 0.05, 0.02)
    d = curve.pooled(c.pooling, c.p, c.percentile)
    assert M.predict_thresholds({("m", "o", "i"): curve}, c) == {
        ("m", "o", "i"): M.invert_curve(x, d, M.critical_difference(c))}
