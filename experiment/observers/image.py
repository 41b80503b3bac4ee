"""The computational observer: simulated participants who answer by looking at the stimulus images.

``experiment simulate --model image`` (issue 8).  For a manifest row it asks
"can you spot any differences in the material covering the two objects?" and
answers from the pictures rather than from a psychometric function written in
the config:

1. **How different the pair looks**, d ≥ 0: the S-CIELAB difference of the two
   PNGs as the configured display shows them, pooled over the object
   (:mod:`experiment.observers.difference`; Zhang and Wandell 1996).  Computed once per
   pair and cached (:mod:`experiment.observers.difference_cache`), so 11 observers × 240
   stimuli cost 240 comparisons, and 0 on a second run.
2. **Whether this observer says yes**: the paper's equations 3–4 with d in
   place of ε,

       P(yes) = γ + (1 − γ − λ) (1 − exp(−(d / α_obs)^β)),

   (:func:`experiment.psychometric.psi`), with the observer's sensitivity
   α_obs = α_median · exp(σ z), z ~ N(0, 1) (log-normal across the
   population: sensitivities are positive and spread multiplicatively), the
   guess rate γ and the lapse rate λ.  An identical pair has d = 0 exactly and
   so P(yes) = γ exactly.

Free constants: α_median, β and the pooling exponent p.  Thresholds at 25 %
(Table 3) identify only the product of the sensitivity scale and the slope
term — the ε at which the population curve crosses 0.25 — so the calibration
(:mod:`analysis.calibration`) fits α_median and p with β, σ, γ, λ held at
their configured values; see the README ("Computational observer").  The
defaults in ``config/observer.toml`` are placeholders until that calibration has
been run on the rendered stimuli.

Interface for :mod:`experiment.simulate` (``load_model(name, cfg, manifest_path,
rows)``)::

    model = ImageObserverModel(cfg, manifest_path, rows)
    for obs in model.draw_observers(11, rng):
        p = obs.p_yes(row)            # row: a manifest row dict

``cfg`` may be an :class:`ObserverConfig`, a path to such a TOML file, None
(``config/observer.toml``), or the experiment's own config object (its
``[simulate] observer_config`` file, seen on its ``[display]``); an object with an
``image_observer`` attribute holding an :class:`ObserverConfig` gives that one.

The display is set in one place, ``[display]`` of the experiment config: the
observer's TOML names that file (``experiment_config``) and has no display of
its own, so the simulated observers always look at the screen the real ones do.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stimuli.configfile import ConfigError, check, load_toml, resolve_path
from stimuli.manifest import read_manifest
from experiment.config import DisplaySection, load_experiment_config
from experiment.observers.calibration_model import (Constants, condition_curves, population_p_yes,
                                                    predict_thresholds)
from experiment.observers.difference_cache import DifferenceCache
from experiment.observers.difference import (DECODES, METRICS, POOLINGS, Display, DifferenceSummary,
                                             MetricParams, pool)
from experiment.psychometric import psi

PROJECT_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_OBSERVER_CONFIG = PROJECT_ROOT / "config" / "observer.toml"


# ----------------------------------------------------------------------------- configuration


@dataclass(frozen=True)
class DisplayConfig:
    """The display (Section 6: NEC 2090UXi, 1600 × 1200, gamma 2.2, seen from 0.9 m)."""

    viewing_distance_m: float = field(default=0.9, metadata=check(lo=0.0, lo_open=True))
    screen_width_cm: float = field(default=40.6, metadata=check(lo=0.0, lo_open=True))
    screen_width_px: int = field(default=1600, metadata=check(lo=1))
    gamma: float = field(default=2.2, metadata=check(lo=0.0, lo_open=True))

    def display(self) -> Display:
        return Display(self.viewing_distance_m, self.screen_width_cm, self.screen_width_px, self.gamma)

    @classmethod
    def of(cls, d: DisplaySection) -> "DisplayConfig":
        """The geometry and gamma of an experiment config's ``[display]``."""
        return cls(d.viewing_distance_m, d.screen_width_cm, d.width_px, d.gamma)


@dataclass(frozen=True)
class MetricConfig:
    """The image difference and its pooling (see :mod:`experiment.observers.difference`)."""

    #: "scielab" (Zhang and Wandell 1996) or "flip" (NVIDIA ꟻLIP).
    name: str = field(default="scielab", metadata=check(choices=METRICS))
    #: How 8-bit values become light: "gamma" (the display's power law) or "srgb".
    decode: str = field(default="gamma", metadata=check(choices=DECODES))
    #: Kernel support in spreads of each Gaussian.
    truncate: float = field(default=2.0, metadata=check(lo=0.5, hi=5.0))
    #: Dilation of the object mask, degrees of visual angle.
    mask_margin_deg: float = field(default=0.1, metadata=check(lo=0.0, hi=5.0))
    #: "minkowski" (summation over visual angle, exponent p) or "percentile" (q).
    pooling: str = field(default="minkowski", metadata=check(choices=POOLINGS))
    p: float = field(default=4.0, metadata=check(lo=0.5, hi=64.0))
    percentile: float = field(default=99.0, metadata=check(lo=0.0, hi=100.0))


@dataclass(frozen=True)
class PopulationConfig:
    """The observers: Weibull link from d to P(yes), sensitivity spread, guess and lapse."""

    #: Median over observers of the Weibull scale α_obs, in units of the pooled d.
    alpha_median: float = field(default=2.0, metadata=check(lo=0.0, lo_open=True))
    #: Standard deviation of ln α_obs across observers.
    alpha_log_sd: float = field(default=0.25, metadata=check(lo=0.0, hi=3.0))
    #: Weibull shape (slope) β of each observer.
    beta: float = field(default=3.0, metadata=check(lo=0.1, hi=50.0))
    #: Guess (false-alarm) rate γ: P(yes) for identical images.
    guess: float = field(default=0.05, metadata=check(lo=0.0, hi=0.5))
    #: Lapse rate λ: P(no) for a glaring difference.
    lapse: float = field(default=0.02, metadata=check(lo=0.0, hi=0.5))


@dataclass(frozen=True)
class ObserverConfig:
    #: The experiment config whose ``[display]`` the observer looks at (relative to the
    #: project root); :func:`load_observer_config` fills :attr:`display` from it.
    experiment_config: str = "config/experiment.toml"
    display: DisplayConfig = field(default=DisplayConfig(), metadata={
        "internal": True, "moved": "the display is set in one place, [display] of the experiment config "
                                   "(the experiment_config key here); remove [display] from this file"})
    metric: MetricConfig = MetricConfig()
    population: PopulationConfig = PopulationConfig()
    #: Where the difference summaries are cached (relative to the project root).
    cache_dir: str = "cache/difference"
    source: str = field(default="<defaults>", metadata={"internal": True})

    def __post_init__(self):
        if self.population.guess + self.population.lapse >= 1.0:
            raise ConfigError("population.guess + population.lapse: must add up to less than 1")

    def metric_params(self) -> MetricParams:
        d, m = self.display, self.metric
        return MetricParams(metric=m.name, ppd=d.display().ppd(), decode=m.decode, gamma=d.gamma,
                            truncate=m.truncate, mask_margin_deg=m.mask_margin_deg)

    def resolve(self, path: str) -> Path:
        return resolve_path(self.source, path, defaults_root=PROJECT_ROOT)

    def with_constants(self, **kw) -> "ObserverConfig":
        """A copy with population or metric constants replaced (``alpha_median=…, p=…``)."""
        pop = {k: v for k, v in kw.items() if k in {f.name for f in dataclasses.fields(PopulationConfig)}}
        met = {k: v for k, v in kw.items() if k in {f.name for f in dataclasses.fields(MetricConfig)}}
        unknown = set(kw) - set(pop) - set(met)
        if unknown:
            raise TypeError(f"unknown constant(s): {', '.join(sorted(unknown))}")
        return dataclasses.replace(self, population=dataclasses.replace(self.population, **pop),
                                   metric=dataclasses.replace(self.metric, **met))


def load_observer_config(path=None, display: DisplaySection | None = None) -> ObserverConfig:
    """Read an observer TOML (default ``config/observer.toml``) and give it its display.

    Parameters
    ----------
    path : str or Path, optional
        The observer's TOML file.
    display : experiment.config.DisplaySection, optional
        The display to look at; default: ``[display]`` of the file's ``experiment_config``.

    Raises
    ------
    ConfigError
        The file does not fit the schema, or it has a ``[display]`` table of its own.
    """
    path = Path(path) if path is not None else DEFAULT_OBSERVER_CONFIG
    cfg = load_toml(ObserverConfig, path)           # a [display] of its own is refused ("moved")
    if display is None:
        exp = cfg.resolve(cfg.experiment_config)
        if not exp.is_file():
            raise ConfigError(f"{path}: experiment_config: {exp} does not exist (the observer looks at "
                              f"the [display] of that experiment config)")
        display = load_experiment_config(exp).display
    return dataclasses.replace(cfg, display=DisplayConfig.of(display))


def observer_config(cfg=None) -> ObserverConfig:
    """An :class:`ObserverConfig` from whatever the caller has (see the module docstring)."""
    if isinstance(cfg, ObserverConfig):
        return cfg
    if cfg is None or isinstance(cfg, (str, Path)):
        return load_observer_config(cfg)
    own = getattr(cfg, "image_observer", None)
    if isinstance(own, ObserverConfig):
        return own
    if isinstance(getattr(cfg, "display", None), DisplaySection) and hasattr(cfg, "simulate"):
        return load_observer_config(cfg.resolve(cfg.simulate.observer_config), display=cfg.display)
    raise TypeError(f"observer_config: expected an ObserverConfig, a path or an experiment config, "
                    f"got {type(cfg).__name__}")


# ----------------------------------------------------------------------------- the model


@dataclass(frozen=True)
class ImageObserver:
    """One simulated participant: a Weibull link with its own sensitivity α."""

    index: int
    alpha: float
    beta: float
    guess: float
    lapse: float
    model: "ImageObserverModel" = field(repr=False, compare=False)

    def p_of_difference(self, d) -> np.ndarray:
        return psi(np.asarray(d, float), self.alpha, self.beta, self.guess, self.lapse)

    def p_yes(self, row) -> float:
        """P(yes) for a manifest row (dict with at least ``stimulus_id``)."""
        return float(self.p_of_difference(self.model.difference(row)))


class ImageObserverModel:
    """``load_model("image", cfg, manifest_path, rows)``: observers who look at the images."""

    name = "image"
    label = "simulated:image"            # the ``observer`` column of a session file

    def __init__(self, cfg=None, manifest_path=None, rows=None, *, cache: DifferenceCache | None = None,
                 jobs: int = 1, progress=None):
        self.cfg = observer_config(cfg)
        self.params = self.cfg.metric_params()
        self.manifest_path = None if manifest_path is None else Path(manifest_path)
        if rows is None:
            rows = read_manifest(self.manifest_path) if self.manifest_path is not None else []
        self.rows = {r["stimulus_id"]: r for r in rows}
        self.cache = cache if cache is not None else DifferenceCache(self.cfg.resolve(self.cfg.cache_dir))
        self.summaries: dict[str, DifferenceSummary] = {}
        if rows:
            if self.manifest_path is None:
                raise ValueError("manifest rows need the manifest path (their image paths are relative to it)")
            self.summaries = self.cache.summaries(self.manifest_path, rows, self.params, jobs=jobs,
                                                  progress=progress)
        self._d = {sid: self._pool(s) for sid, s in self.summaries.items()}

    def _pool(self, s: DifferenceSummary) -> float:
        m = self.cfg.metric
        return pool(s, m.pooling, m.p, m.percentile)

    def difference(self, row) -> float:
        """The pooled difference d of a manifest row (0 for a byte-identical pair)."""
        sid = row["stimulus_id"]
        d = self._d.get(sid)
        if d is not None:
            return d
        if row.get("reference_sha256") and row.get("reference_sha256") == row.get("test_sha256"):
            return 0.0
        if self.manifest_path is None:
            raise KeyError(f"stimulus {sid!r} is not in the manifest this model was built from")
        s = self.cache.summaries(self.manifest_path, [row], self.params)[sid]
        self.summaries[sid] = s
        self._d[sid] = d = self._pool(s)
        return d

    def alphas(self, z) -> np.ndarray:
        """α_obs for standard-normal draws z."""
        p = self.cfg.population
        return p.alpha_median * np.exp(p.alpha_log_sd * np.asarray(z, float))

    def draw_observers(self, n: int, rng: np.random.Generator) -> list[ImageObserver]:
        """n participants with log-normal sensitivities (one N(0, 1) draw each from ``rng``)."""
        p = self.cfg.population
        z = rng.standard_normal(int(n))
        return [ImageObserver(i, float(a), p.beta, p.guess, p.lapse, self) for i, a in enumerate(self.alphas(z))]

    def expected_p_yes(self, row, nodes: int = 48) -> float:
        """P(yes) averaged over the population (Gauss–Hermite over z), for reports and calibration."""
        p = self.cfg.population
        return float(population_p_yes(self.difference(row), p.alpha_median, p.alpha_log_sd, p.beta,
                                      p.guess, p.lapse, nodes))

    def predicted_thresholds(self) -> dict:
        """``{(material, object, illumination): (ε̂, status)}``: the 25 % thresholds this population predicts
        for the manifest's conditions (:func:`experiment.observers.calibration_model.predict_thresholds`),
        e.g. for the analysis report of a simulated run beside σ3·s."""
        rows = [r for sid, r in self.rows.items() if sid in self.summaries]
        return predict_thresholds(condition_curves(rows, self.summaries), Constants.from_config(self.cfg))


def ppd_of(cfg=None) -> float:
    """Pixels per degree of the configured display (61.9 for the paper's)."""
    return observer_config(cfg).display.display().ppd()


__all__ = ["DisplayConfig", "MetricConfig", "PopulationConfig", "ObserverConfig", "load_observer_config",
           "observer_config",
           "ImageObserver", "ImageObserverModel", "ppd_of", "DEFAULT_OBSERVER_CONFIG"]
