"""experiment.psychometric: equations 3–5, the three families of F and the threshold statuses."""
import math

import numpy as np
import pytest

from experiment.psychometric import (F, FAMILIES, STATUSES, expit, log_expit, psi, psi_inverse, threshold,
                                     thresholds_array)

# True functions of the families with similar thresholds (location, scale).
TRUE_FAM = {"weibull": (10.0, 2.5), "gumbel": (10.0, 3.0), "logistic": (9.0, 2.0)}


# ----------------------------------------------------------------------------- equation 5


def test_equation5_closed_form():
    a, b, g, l = 10.0, 2.5, 0.05, 0.03
    t = threshold(0.25, a, b, g, l)
    assert t.status == "ok"
    assert t.value == pytest.approx(a * math.log((1 - g - l) / (1 - 0.25 - l)) ** (1 / b), rel=1e-14)
    assert psi(t.value, a, b, g, l) == pytest.approx(0.25, abs=1e-14)
    for p in (0.5, 0.75):
        tp = threshold(p, a, b, g, l)
        assert tp.value == pytest.approx(a * math.log((1 - g - l) / (1 - p - l)) ** (1 / b), rel=1e-14)


def test_equation5_gamma_at_and_above_criterion():
    t = threshold(0.25, 10, 2.5, 0.25, 0.03)
    assert t.value == 0.0 and t.status == "below"          # eq. 5 is exactly 0 at γ = 0.25
    t = threshold(0.25, 10, 2.5, 0.3, 0.03)
    assert t.value == 0.0 and t.status == "below"          # undefined: the paper prints 0.0
    # Just above γ = 0.25: small but positive, computed without cancellation (log1p).
    t = threshold(0.25, 10, 2.5, 0.25 - 1e-9, 0.03)
    assert t.status == "ok" and 0 < t.value < 1e-2
    expect = 10 * (1e-9 / 0.72) ** (1 / 2.5)
    assert t.value == pytest.approx(expect, rel=1e-6)


def test_threshold_above_and_extrapolated():
    t = threshold(0.75, 10, 2.5, 0.05, 0.3)                # ψ tops out at 0.7
    assert t.status == "above" and t.value == math.inf
    t = threshold(0.25, 40, 2.5, 0.05, 0.03, x_max=18.0)   # like the paper's 25.4
    assert t.status == "extrapolated" and t.value > 18
    assert threshold(0.25, float("nan"), 2, 0.1, 0.1).status == "undefined"


@pytest.mark.parametrize("family", FAMILIES)
def test_inverse_round_trip(family):
    a, b = TRUE_FAM[family]
    for p in (0.2, 0.25, 0.5, 0.75, 0.9):
        x = psi_inverse(p, a, b, 0.1, 0.05, family)
        assert psi(x, a, b, 0.1, 0.05, family) == pytest.approx(p, abs=1e-12)
    vals, codes = thresholds_array(np.array([0.05, 0.25, 0.97]), a, b, 0.1, 0.05, family)
    assert [STATUSES[c] for c in codes] == ["below", "ok", "above"]


def test_families_share_equation3_form():
    x = np.linspace(0, 30, 61)
    for fam in FAMILIES:
        a, b = TRUE_FAM[fam]
        y = psi(x, a, b, 0.1, 0.05, fam)
        assert np.all(np.diff(y) >= 0) and y[-1] <= 0.95 + 1e-12 and y[0] >= 0.1 - 1e-12
    assert psi(0.0, 10, 2.5, 0.1, 0.05) == pytest.approx(0.1)   # Weibull: ψ(0) = γ
    # F of the Weibull is eq. 4.
    assert psi(7.0, 10, 2.5, 0, 0) == pytest.approx(1 - math.exp(-(0.7 ** 2.5)))


def test_F_of_each_family_is_its_formula():
    x = np.array([0.5, 4.0, 9.0, 17.0])
    assert np.allclose(F(x, 10.0, 2.5, "weibull"), 1 - np.exp(-(x / 10.0) ** 2.5), rtol=1e-14)
    assert np.allclose(F(x, 10.0, 3.0, "gumbel"), 1 - np.exp(-np.exp((x - 10.0) / 3.0)), rtol=1e-14)
    assert np.allclose(F(x, 9.0, 2.0, "logistic"), 1 / (1 + np.exp(-(x - 9.0) / 2.0)), rtol=1e-14)
    assert F(-3.0, 10.0, 2.5) == 0.0                         # the Weibull starts at ε = 0
    with pytest.raises(ValueError, match="unknown family"):
        F(x, 1.0, 1.0, "probit")


def test_expit_has_no_overflow_in_either_tail():
    with np.errstate(over="raise", invalid="raise", divide="raise"):     # underflow to 0 is fine
        u = np.array([-1000.0, -30.0, 0.0, 30.0, 1000.0])
        e, le = expit(u), log_expit(u)
    assert e[0] == 0.0 and e[2] == 0.5 and e[-1] == 1.0
    assert le[0] == -1000.0 and le[-1] == 0.0 and le[1] == pytest.approx(math.log(1 / (1 + math.exp(30))))
