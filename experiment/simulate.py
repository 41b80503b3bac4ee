"""Simulated observers for Section 6's yes/no task: which model answers (pilots, analysis tests, recovery).

A model turns a manifest row (one stimulus pair and its condition) into the
probability that an observer answers "yes, I see a difference".  The runner
(:func:`experiment.run.simulate_sessions`) draws the answers and writes session
files in exactly the format of real observers, so that the analysis cannot
tell them apart except by the ``observer`` column.

The interface, for any model::

    model = load_model(name, cfg, manifest_path, rows)
    observers = model.draw_observers(n, rng)      # list, one per participant
    p = observers[k].p_yes(row)                   # row: a manifest row dict

``weibull`` (:mod:`experiment.observers.weibull`) follows equations 3–4 of the
paper per condition, with the parameters of ``[simulate]`` in the config and a
between-observer spread of α.  ``image`` (:mod:`experiment.observers.image`)
answers from the stimulus images, with the display geometry of the experiment
config.
"""
from __future__ import annotations

import math
import os

from stimuli.configfile import ConfigError
from stimuli.errors import UserError
from stimuli.progress import bar as progress_bar, follow
from experiment.observers.weibull import WeibullModel

MODELS = ("weibull", "image")


class ModelError(UserError):
    """A model that cannot be used (unknown, or not available yet)."""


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
    # Lazy: the image observer pulls in scipy's FFT and ndimage, which `experiment run` never needs.
    from experiment.observers.image import ImageObserverModel, load_observer_config
    try:                                   # the observers look at this experiment's own display
        ocfg = load_observer_config(cfg.resolve(cfg.simulate.observer_config), display=cfg.display)
    except ConfigError as e:
        raise ModelError(str(e)) from None
    bar = progress_bar(total=len(rows), desc="image observer: pair differences", unit="pair", leave=False)
    try:
        model = ImageObserverModel(ocfg, manifest_path, rows, jobs=os.cpu_count() or 1, progress=follow(bar))
    except FileNotFoundError as e:
        raise ModelError(f"--model image: {e}") from None
    finally:
        bar.close()
    model.observer_label = model.label
    return model


__all__ = ["MODELS", "ModelError", "load_model"]
