"""Simulated observers with a known Weibull ψ (equations 3–4): ``experiment simulate --model weibull``.

Every simulated observer of the project whose answers follow a psychometric
function written down in advance is built from :class:`Weibull`, the
parameters (α, β, γ, λ) of equation 3 with the Weibull F of equation 4:

* :class:`WeibullModel` and :class:`WeibullObserver`: the runner's observers
  (:func:`experiment.run.simulate_sessions`), one ψ per condition from the
  ``[simulate]`` section of the experiment config, α scaled per observer by
  exp(N(0, ``alpha_spread``));
* :mod:`analysis.synthetic`'s populations (recovery tests, ``make pilot`` on
  synthetic stimuli) build their conditions' ψ as :class:`Weibull` too.

An observer's probability of "yes, I see a difference" at degradation ε is
ψ(ε); a catch trial (identical pair) is ε = 0, so ψ(0) = γ, the guess rate.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from experiment.psychometric import P_THRESHOLD, Threshold, psi, threshold


@dataclass(frozen=True)
class Weibull:
    """Parameters of equation 3 with the Weibull F of equation 4.

    Attributes
    ----------
    alpha, beta : float
        Weibull scale (ε units) and shape.
    gamma, lam : float
        Guess and lapse rates.
    """

    alpha: float
    beta: float
    gamma: float
    lam: float

    def psi(self, x) -> np.ndarray:
        """ψ(x), equation 3."""
        return psi(x, self.alpha, self.beta, self.gamma, self.lam)

    def threshold(self, p: float = P_THRESHOLD, x_max: float | None = None) -> Threshold:
        """ε at ψ = p, equation 5 (with its status; ``x_max`` the largest tested ε)."""
        return threshold(p, self.alpha, self.beta, self.gamma, self.lam, x_max=x_max)

    @classmethod
    def with_threshold(cls, eps25: float, beta=2.5, gamma=0.05, lam=0.03) -> "Weibull":
        """The ψ whose 25 % point (equation 5) is ``eps25``."""
        return cls(eps25 / math.log((1 - gamma - lam) / (0.75 - lam)) ** (1 / beta), beta, gamma, lam)


@dataclass(frozen=True)
class WeibullObserver:
    """One simulated observer: the condition's ψ with α scaled by ``alpha_scale``.

    ``sim`` is the experiment config's ``[simulate]`` section
    (:class:`experiment.config.SimulateSection`), whose ``params_for(material,
    object, illumination)`` gives the condition's (α, β, γ, λ).
    """

    sim: object
    alpha_scale: float

    def weibull(self, row) -> Weibull:
        """This observer's ψ for the condition of a manifest row."""
        a, b, g, lam = self.sim.params_for(row["material"], row["object"], row["illumination"])
        return Weibull(a * self.alpha_scale, b, g, lam)

    def p_yes(self, row) -> float:
        """P("yes") for a manifest row: ψ(ε), ψ(0) = γ for a catch trial (identical pair)."""
        eps = 0.0 if row.get("pair_kind") == "identical" else float(row["eps"])
        return float(self.weibull(row).psi(eps))


@dataclass(frozen=True)
class WeibullModel:
    """``load_model("weibull", …)``: observers whose ψ per condition is the config's ``[simulate]``."""

    sim: object

    observer_label = "simulated:weibull"

    def draw_observers(self, n: int, rng: np.random.Generator) -> list[WeibullObserver]:
        """n observers, α scaled by exp(N(0, alpha_spread)) each (one normal draw per observer)."""
        spread = self.sim.alpha_spread
        scales = np.exp(rng.normal(0.0, spread, size=n)) if spread > 0 else np.ones(n)
        return [WeibullObserver(self.sim, float(s)) for s in scales]

    def predicted_thresholds(self, rows) -> dict:
        """``{(material, object, illumination): (ε̂, status)}``: the 25 % threshold
        (equation 5) of the median observer's ψ per condition, what a pilot's
        analysis should recover."""
        x_max = max((float(r["eps"]) for r in rows), default=None)
        out = {}
        for r in rows:
            key = (r["material"], r["object"], r["illumination"])
            if key not in out:
                t = Weibull(*self.sim.params_for(*key)).threshold(P_THRESHOLD, x_max=x_max)
                out[key] = (float(t.value), t.status)
        return out


__all__ = ["Weibull", "WeibullObserver", "WeibullModel"]
