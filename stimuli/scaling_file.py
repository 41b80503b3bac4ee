"""Read the analysis' scaling file: a new BTF's σ3 → the safe threshold εσ (Sections 7–9).

Filip et al. 2008 fit, per illumination, one scale ``s`` so that
``εσ = s·σ3`` predicts the perceptual threshold of any new sample (Section 7,
Figure 9; validated in Section 8), capped at 6.0; Section 9 then reduces each
sample at its threshold before compressing it (Table 4) and reads the preserved
directions off the substitution maps (Figure 15).

The file is the one ``analyze`` writes (``scaling.json``, documented in the
analysis' ``analysis/scalingfile.py``, format ``"btf-reduction-scaling"``,
version 1).  Only the keys needed to compute εσ are read here::

    {"format": "btf-reduction-scaling", "version": 1,
     "metric_units": "sd",          # "sd": s multiplies √σ3 (L*); "variance": s multiplies σ3 (L*²)
     "cap": 6.0,                    # εσ = min(s·metric, cap); null = uncapped
     "s": {"point": 0.48, "grace": 0.68, "grassplain": 0.77},   # null = no fit for it
     ...}                           # everything else is carried along, not checked

σ3 is always passed as the variance (L*², as :mod:`stimuli.statistics`
computes it).  Without an illumination, εσ is the mean over the file's
illuminations of the capped per-illumination values (the paper's "average"
threshold, the one its Section 9 uses).

This is a reader of its own, not an import of ``analysis`` (``stimuli`` does
not depend on the analysis package); pure standard library.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

FORMAT = "btf-reduction-scaling"
VERSION = 1


class ScalingFileError(ValueError):
    """A scaling file that cannot be used; the message names the file and the field."""


@dataclass(frozen=True)
class Scaling:
    """The per-illumination scale s of εσ = min(s·σ, cap)."""

    s: dict                          # illumination → s (NaN where the analysis had no fit)
    metric_units: str = "sd"
    cap: float | None = 6.0
    path: str = ""
    extra: dict = field(default_factory=dict, compare=False)

    def metric_value(self, sigma3_variance: float) -> float:
        """√σ3 (``metric_units = "sd"``) or σ3 (``"variance"``)."""
        v = float(sigma3_variance)
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"sigma3 must be a finite variance >= 0, got {sigma3_variance!r}")
        return math.sqrt(v) if self.metric_units == "sd" else v

    def _one(self, s: float, m: float) -> float:
        e = s * m
        return min(e, self.cap) if self.cap is not None else e

    def eps_sigma(self, sigma3_variance: float, illumination: str | None = None) -> float:
        """εσ for one illumination, or the mean over the file's illuminations."""
        m = self.metric_value(sigma3_variance)
        if illumination is not None:
            s = self.s_for(illumination)
            return self._one(s, m)
        vals = [self._one(s, m) for s in self.s.values() if math.isfinite(s)]
        if not vals:
            raise ScalingFileError(f"{self.path}: s: no illumination has a finite scale")
        return sum(vals) / len(vals)

    def s_for(self, illumination: str) -> float:
        """s of ``illumination``; a clear error if the file lacks it or has no fit for it."""
        if illumination not in self.s:
            raise ScalingFileError(f"{self.path}: s.{illumination}: no such illumination "
                                   f"(the file has {', '.join(sorted(self.s))})")
        s = self.s[illumination]
        if not math.isfinite(s):
            raise ScalingFileError(f"{self.path}: s.{illumination}: null (the analysis had no fit)")
        return s

    def describe(self, sigma3_variance: float, illumination: str | None = None) -> str:
        """One line saying how εσ came about, for reports."""
        unit = "sd σ3" if self.metric_units == "sd" else "σ3"
        m = self.metric_value(sigma3_variance)
        cap = "uncapped" if self.cap is None else f"cap {self.cap:g}"
        which = illumination if illumination is not None else "mean of " + "/".join(sorted(self.s))
        return (f"{Path(self.path).name}: s({which}) x {unit} {m:.3g} -> "
                f"{self.eps_sigma(sigma3_variance, illumination):.3g} ({cap})")


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def load_scaling(path) -> Scaling:
    """Read and check a scaling file; :class:`ScalingFileError` names file and field."""
    path = Path(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScalingFileError(f"{path}: no such scaling file") from None
    except OSError as e:
        raise ScalingFileError(f"{path}: cannot read scaling file ({e.strerror})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ScalingFileError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(d, dict):
        raise ScalingFileError(f"{path}: expected a JSON object")
    if d.get("format") != FORMAT:
        raise ScalingFileError(f"{path}: format: expected {FORMAT!r}, got {d.get('format')!r}")
    if d.get("version") != VERSION:
        raise ScalingFileError(f"{path}: version: expected {VERSION}, got {d.get('version')!r}")
    units = d.get("metric_units")
    if units not in ("sd", "variance"):
        raise ScalingFileError(f"{path}: metric_units: expected 'sd' or 'variance', got {units!r}")
    s = d.get("s")
    if not isinstance(s, dict) or not s:
        raise ScalingFileError(f"{path}: s: expected an object of illumination -> number, got {s!r}")
    ss = {}
    for k, v in s.items():
        if v is None:
            ss[k] = float("nan")
        elif _number(v) and v >= 0:
            ss[k] = float(v)
        else:
            raise ScalingFileError(f"{path}: s.{k}: expected a number >= 0 or null, got {v!r}")
    if not any(math.isfinite(v) for v in ss.values()):
        raise ScalingFileError(f"{path}: s: every illumination is null")
    cap = d.get("cap", 6.0)
    if cap is not None and not (_number(cap) and cap > 0):
        raise ScalingFileError(f"{path}: cap: expected a number > 0 or null, got {cap!r}")
    known = {"format", "version", "metric_units", "cap", "s"}
    return Scaling(ss, units, None if cap is None else float(cap), str(path),
                   {k: v for k, v in d.items() if k not in known})
