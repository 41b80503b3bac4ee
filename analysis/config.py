"""The ``[analysis]`` table of a TOML configuration: typed, validated settings of ``analyze``.

Read by :func:`stimuli.configfile.load_toml` (same rules and messages as the rest of
the project's configuration: unknown key, wrong type or impossible value is a
:class:`stimuli.configfile.ConfigError` naming file, key and what was expected).
``config/analysis.toml`` documents every key; all of them are optional.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from stimuli.configfile import ConfigError, check, load_toml
from stimuli.scaling_file import DEFAULT_CAP, SIGMA_UNITS

from experiment.psychometric import FAMILIES

#: The project's analysis configuration file, used when ``--config`` is not given.
DEFAULT_ANALYSIS_CONFIG = Path(__file__).resolve().parent.parent / "config" / "analysis.toml"


@dataclass(frozen=True)
class AnalysisConfig:
    #: Parametric-bootstrap refits per psychometric function (≥ 1000 for 95 % intervals).
    n_boot: int = field(default=1000, metadata=check(lo=0))
    #: Families fitted to every condition; the best by AIC is reported (Section 6).
    families: tuple[str, ...] = field(default=FAMILIES, metadata=check(choices=FAMILIES, nonempty=True))
    #: Family whose thresholds are reported and bootstrapped; "best" takes the best per condition.
    family: str = field(default="weibull", metadata=check(choices=FAMILIES + ("best",)))
    #: Cap of εσ = s·σ3 (Section 7: 6.0 "to preserve correct shadowing effects"; the same default as
    #: a scaling file without a cap, :data:`stimuli.scaling_file.DEFAULT_CAP`).
    cap: float = field(default=DEFAULT_CAP, metadata=check(lo=0.0, lo_open=True))
    #: Samples left out of R and s (the paper: R = 0.90 without "alu").
    leave_out: tuple[str, ...] = ()
    #: Materials held out of R and s and validated against the fitted scaling (Section 8).
    validation: tuple[str, ...] = ()
    #: Object whose thresholds enter R and s (the paper: the sphere).
    scaling_object: str = "sphere"
    #: σ in s·σ: "sd" (√ of the manifest's L*² variances, L* units like ε) or "variance".
    sigma_units: str = field(default="sd", metadata=check(choices=SIGMA_UNITS))
    #: Leave thresholds that are not "ok" (below, extrapolated) out of R and s.
    drop_flagged: bool = False
    #: A timed-out trial counts as "no" (the paper) or is left out ("missing").
    timeouts: str = field(default="no", metadata=check(choices=("no", "missing")))
    #: Per-observer fits: pooled over materials per scene, per condition, both, or none.
    observer_fits: str = field(default="scene", metadata=check(choices=("none", "scene", "condition", "both")))
    #: Seed of every bootstrap (each fit derives its own stream from it and its name).
    seed: int = field(default=0, metadata=check(lo=0))
    #: Worker processes for the fits; 0 = one per CPU core.
    workers: int = field(default=0, metadata=check(lo=0))

    @property
    def n_workers(self) -> int:
        """The worker processes :attr:`workers` asks for: 0 counts the CPU cores."""
        return self.workers or (os.cpu_count() or 1)


@dataclass(frozen=True)
class AnalysisFile:
    """The root of an analysis TOML file: one ``[analysis]`` table."""

    analysis: AnalysisConfig = AnalysisConfig()
    source: str = field(default="<defaults>", metadata={"internal": True})


def load_analysis_config(path=None) -> AnalysisConfig:
    """The ``[analysis]`` table of ``path``; the project's ``config/analysis.toml`` (or the
    built-in defaults if it is missing) when ``path`` is None."""
    if path is None:
        if not DEFAULT_ANALYSIS_CONFIG.exists():
            return AnalysisConfig()
        path = DEFAULT_ANALYSIS_CONFIG
    return load_toml(AnalysisFile, path).analysis


__all__ = ["AnalysisConfig", "AnalysisFile", "ConfigError", "load_analysis_config", "DEFAULT_ANALYSIS_CONFIG"]
