"""Simulated observers for Section 6's yes/no task: pilots, analysis tests, recovery benchmarks.

A model turns a manifest row (one stimulus pair and its condition) into the
probability that an observer answers "yes, I see a difference".  The runner
(:func:`experiment.run.simulate_sessions`) draws the answers and writes session
files in exactly the format of real observers, so that the analysis cannot
tell them apart except by the ``observer`` column.

The interface, for any model::

    model = load_model(name, cfg, manifest_path, rows)
    observers = model.draw_observers(n, rng)      # list, one per participant
    p = observers[k].p_yes(row)                   # row: a manifest row dict

``weibull`` follows equations 3–4 of the paper per condition, with the
parameters of ``[simulate]`` in the config and a between-observer spread of α.
``image`` (an image-difference observer, ``experiment/image_observer.py``) is
another engineer's part; until that module exists it is a clear error, not a
stand-in.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from analysis.psychometric import psi

MODELS = ("weibull", "image")


class ModelError(ValueError):
    """A model that cannot be used (unknown, or not available yet)."""


@dataclass(frozen=True)
class WeibullObserver:
    """One simulated observer: the condition's ψ with α scaled by ``alpha_scale``."""
    sim: object                 # the SimulateSection
    alpha_scale: float

    def params(self, row) -> tuple[float, float, float, float]:
        a, b, g, lam = self.sim.params_for(row["material"], row["object"], row["illumination"])
        return a * self.alpha_scale, b, g, lam

    def p_yes(self, row) -> float:
        a, b, g, lam = self.params(row)
        # Catch trials (identical pairs) are ε = 0: ψ(0) = γ, the guess rate.
        eps = 0.0 if row.get("pair_kind") == "identical" else float(row["eps"])
        return float(psi(eps, a, b, g, lam, "weibull"))


@dataclass(frozen=True)
class WeibullModel:
    sim: object

    observer_label = "simulated:weibull"

    def draw_observers(self, n: int, rng: np.random.Generator) -> list[WeibullObserver]:
        spread = self.sim.alpha_spread
        scales = np.exp(rng.normal(0.0, spread, size=n)) if spread > 0 else np.ones(n)
        return [WeibullObserver(self.sim, float(s)) for s in scales]

    def predicted_thresholds(self, rows) -> dict:
        """``{(material, object, illumination): (ε̂, status)}``: the 25 % threshold
        (equation 5) of the median observer's ψ per condition, what a pilot's
        analysis should recover."""
        from analysis.psychometric import threshold
        x_max = max((float(r["eps"]) for r in rows), default=None)
        out = {}
        for r in rows:
            key = (r["material"], r["object"], r["illumination"])
            if key not in out:
                t = threshold(0.25, *self.sim.params_for(*key), x_max=x_max)
                out[key] = (float(t.value), t.status)
        return out


def load_model(name: str, cfg, manifest_path, rows):
    """The model ``name`` for the stimuli ``rows`` of ``manifest_path``; ``cfg`` is the ExperimentConfig."""
    if name == "weibull":
        for r in rows:
            a, b, g, lam = cfg.simulate.params_for(r["material"], r["object"], r["illumination"])
            if not (a > 0 and b > 0 and 0 <= g and 0 <= lam and g + lam < 1 and math.isfinite(a * b)):
                raise ModelError(f"{cfg.source}: simulate: invalid Weibull parameters for "
                                 f"{r['stimulus_id']}: alpha={a}, beta={b}, gamma={g}, lam={lam}")
        return WeibullModel(cfg.simulate)
    if name == "image":
        return _image_model(cfg, manifest_path, rows)
    raise ModelError(f"unknown model {name!r}; expected one of {', '.join(MODELS)}")


def _image_model(cfg, manifest_path, rows):
    """The image observer (issue 8) with this experiment's display geometry."""
    import dataclasses

    from stimuli.configfile import ConfigError, load_toml

    from experiment.observers.image import ImageObserverModel, ObserverConfig
    path = cfg.resolve(cfg.simulate.observer_config)
    try:
        ocfg = load_toml(ObserverConfig, path)
    except ConfigError as e:
        raise ModelError(str(e)) from None
    d = cfg.display
    ocfg = dataclasses.replace(ocfg, display=dataclasses.replace(
        ocfg.display, viewing_distance_m=d.viewing_distance_m, screen_width_cm=d.screen_width_cm,
        screen_width_px=d.width_px, gamma=d.gamma))
    from tqdm import tqdm
    bar = tqdm(total=len(rows), desc="image observer: pair differences", unit="pair", leave=False)

    def progress(done, total):
        bar.total = total
        bar.n = done
        bar.refresh()
    try:
        model = ImageObserverModel(ocfg, manifest_path, rows, jobs=os.cpu_count() or 1, progress=progress)
    except FileNotFoundError as e:
        raise ModelError(f"--model image: {e}") from None
    finally:
        bar.close()
    model.observer_label = model.label
    return model
