"""The saved psychophysical scaling: a JSON file that turns a new BTF's σ3 into εσ (Sections 7–8).

``analyze`` writes ``scaling.json`` into its output folder; ``stimuli`` (or
anyone) reads it with :func:`load_scaling` and reduces a new BTF at
``scaling.eps_sigma(sigma3)``.  Pure standard library: importing it pulls in
neither numpy nor a renderer.

Format (JSON object, version 1)::

    {
      "format": "btf-reduction-scaling",
      "version": 1,
      "criterion_p": 0.25,            # ε̂ is the ε that 25 % of observers detect (Section 7)
      "metric": "sigma3",             # which BTF variance of Section 4 is scaled
      "metric_units": "sd",           # "sd": s multiplies √σ3 (L*); "variance": s multiplies σ3 (L*²)
      "cap": 6.0,                     # εσ = min(s·metric, cap); null = uncapped
      "object": "sphere",             # the scene object whose thresholds were scaled
      "s": {"point": 0.48, "grace": 0.68, "grassplain": 0.77},   # least-squares s per illumination
      "family": "weibull",            # psychometric family of the thresholds
      "leave_out": [], "drop_flagged": false,
      "samples": [{"material": "alu", "sigma3": 73.9, "eps_hat": {"point": 5.5, ...},
                   "status": {"point": "ok", ...}}, ...],     # what s was fitted to (σ3 as variance, L*²)
      "correlations": {"sigma1": 0.48, "sigma2": 0.67, "sigma3": 0.76},
      "manifest_sha256": "…", "created": "2008-…", "app_version": "0.1.0"
    }

σ3 is always given to :meth:`Scaling.eps_sigma` as the **variance** (L*²),
as :mod:`stimuli.statistics` and the manifest store it; the file's
``metric_units`` says whether s applies to it or to its square root.
Without an illumination the result is the mean over the file's
illuminations of the capped εσ (the paper's yellow "average" bars,
Figure 9), the value the paper uses to count kA.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

FORMAT = "btf-reduction-scaling"
VERSION = 1


class ScalingFileError(ValueError):
    """A scaling file that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class Scaling:
    s: dict                      # illumination → s
    metric_units: str = "sd"
    cap: float | None = 6.0
    metric: str = "sigma3"
    criterion_p: float = 0.25
    object: str = "sphere"
    extra: dict = field(default_factory=dict, compare=False)

    def metric_value(self, sigma3_variance: float) -> float:
        """√σ3 or σ3, per ``metric_units``."""
        v = float(sigma3_variance)
        if v < 0 or not math.isfinite(v):
            raise ValueError(f"sigma3 must be a finite variance >= 0, got {sigma3_variance!r}")
        return math.sqrt(v) if self.metric_units == "sd" else v

    def eps_sigma(self, sigma3_variance: float, illumination: str | None = None) -> float:
        """εσ = min(s·σ, cap) for ``illumination``, or the mean over the file's illuminations."""
        m = self.metric_value(sigma3_variance)

        def one(s):
            e = s * m
            return min(e, self.cap) if self.cap is not None else e

        if illumination is not None:
            if illumination not in self.s:
                raise KeyError(f"no scaling for illumination {illumination!r}; the file has {sorted(self.s)}")
            return one(self.s[illumination])
        vals = [one(s) for s in self.s.values() if math.isfinite(s)]
        return sum(vals) / len(vals) if vals else float("nan")

    def to_dict(self) -> dict:
        d = {"format": FORMAT, "version": VERSION, "criterion_p": self.criterion_p, "metric": self.metric,
             "metric_units": self.metric_units, "cap": self.cap, "object": self.object,
             "s": {k: (v if math.isfinite(v) else None) for k, v in self.s.items()}}
        d.update(self.extra)
        return d


def dumps(scaling: Scaling) -> str:
    return json.dumps(scaling.to_dict(), indent=1, allow_nan=False, default=_json_default)


def _json_default(o):
    if hasattr(o, "item"):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def save_scaling(path, scaling: Scaling) -> Path:
    """Write ``scaling`` to ``path`` atomically."""
    from stimuli.files import atomic_write_text
    return atomic_write_text(path, dumps(scaling))


def load_scaling(path) -> Scaling:
    """Read and check a scaling file written by :func:`save_scaling`."""
    path = Path(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise ScalingFileError(f"{path}: cannot read scaling file ({e.strerror})") from None
    except json.JSONDecodeError as e:
        raise ScalingFileError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise ScalingFileError(f"{path}: format: expected {FORMAT!r}")
    if d.get("version") != VERSION:
        raise ScalingFileError(f"{path}: version: expected {VERSION}, got {d.get('version')!r}")
    if d.get("metric_units") not in ("sd", "variance"):
        raise ScalingFileError(f"{path}: metric_units: expected 'sd' or 'variance', got {d.get('metric_units')!r}")
    s = d.get("s")
    if not isinstance(s, dict) or not s:
        raise ScalingFileError(f"{path}: s: expected an object of illumination → number")
    ss = {}
    for k, v in s.items():
        if v is None:
            ss[k] = float("nan")
        elif isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
            ss[k] = float(v)
        else:
            raise ScalingFileError(f"{path}: s.{k}: expected a number, got {v!r}")
    cap = d.get("cap")
    if cap is not None and not (isinstance(cap, (int, float)) and cap > 0):
        raise ScalingFileError(f"{path}: cap: expected a number > 0 or null, got {cap!r}")
    known = {"format", "version", "criterion_p", "metric", "metric_units", "cap", "object", "s"}
    return Scaling(ss, d["metric_units"], None if cap is None else float(cap), d.get("metric", "sigma3"),
                   float(d.get("criterion_p", 0.25)), d.get("object", "sphere"),
                   {k: v for k, v in d.items() if k not in known})


__all__ = ["FORMAT", "VERSION", "Scaling", "ScalingFileError", "save_scaling", "load_scaling", "dumps"]
