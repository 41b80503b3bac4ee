"""``scaling.json``: the saved psychophysical scaling that turns a new BTF's σ3 into εσ (Sections 7–9).

Filip et al. 2008 fit, per illumination, one scale ``s`` so that the
threshold of any new sample is predicted from its BTF variance σ3 as
εσ = min(s·σ, cap) (Section 7, Figure 9; validated in Section 8), the cap
of 6.0 L* "to preserve correct shadowing effects" of rough samples.
Section 9 reduces each sample at that threshold before compressing it
(Table 4) and reads the preserved directions off the substitution maps
(Figure 15).

This module is the one definition of the file and of εσ: ``analyze`` writes
the file with :func:`save_scaling` (:mod:`analysis.pipeline`), ``analyze
--scaling``, ``stimuli compress --scaling`` and ``bench/compress.py`` read it
with :func:`load_scaling`, and the analysis' Section 7 computes its εσ with
:func:`eps_sigma` and :func:`sigma_metric` (docs/architecture.md,
Conventions).  It lives in ``stimuli``, the lowest layer that reads it.

Format (JSON object, version 2; keys in this order, one-space indent)::

    {
      "format": "btf-reduction-scaling",
      "version": 2,
      "criterion_p": 0.25,            # ε̂ is the ε that 25 % of observers detect (Section 7)
      "metric": "sigma3",             # which BTF variance of Section 4 is scaled
      "metric_units": "sd",           # "sd": s multiplies √σ3 (L*); "variance": s multiplies σ3 (L*²)
      "cap": 6.0,                     # εσ = min(s·σ, cap); null = uncapped; absent = DEFAULT_CAP
      "object": "sphere",             # the scene object whose thresholds were scaled
      "s": {"point": 0.48, "grace": 0.68, "grassplain": 0.77},   # least-squares s per illumination
      "degenerate": {"grace": "every input (8) is 'below' ..."},  # the s that rest on degenerate inputs, and why
      "family": "weibull",            # from here on: carried along as ``Scaling.extra``, not checked
      "leave_out": [], "drop_flagged": false,
      "samples": [{"material": "alu", "sigma3": 73.9, "eps_hat": {"point": 5.5, ...},
                   "status": {"point": "ok", ...},
                   "eps_used": {"point": 5.5, ...},           # what entered s (null: did not enter)
                   "flags": {"point": ["no_zero_level"], ...}}, ...],   # the fit's flags (σ3 as variance, L*²)
      "correlations": {"sigma1": 0.48, "sigma2": 0.67, "sigma3": 0.76},
      "manifest_sha256": "…", "created": "2008-…", "app_version": "0.1.0"
    }

Reading rules (the same for every reader, since there is one):

* ``format``, ``version`` and ``metric_units`` are required; ``criterion_p``,
  ``metric`` and ``object`` default to 0.25, "sigma3" and "sphere".
* ``cap`` absent means the paper's cap, :data:`DEFAULT_CAP` = 6.0; an
  explicit ``null`` means uncapped; otherwise a number > 0.
* ``s.NAME`` is a finite number ≥ 0 or ``null`` (the analysis had no fit
  for that illumination).  A negative, non-finite (``NaN``/``Infinity``) or
  non-numeric s is refused: a negative εσ is no threshold, and guessing
  what was meant would reduce a BTF at a wrong ε.
* A file whose every s is ``null`` is refused: it has no usable scaling.
* ``degenerate`` (version 2) maps an illumination of ``s`` to the reason
  its s rests on degenerate inputs (``analyze``: every input "below", or one
  extrapolated beyond twice its largest tested ε; :mod:`analysis.scaling`);
  an s not named is sound.  Required in version 2.  A version 1 file (written
  before the marks) still loads, with no s marked, and its samples lack
  ``eps_used`` and ``flags``; it is written back as version 2.
* A use of a degenerate s is refused (:meth:`Scaling.check_not_degenerate`)
  unless the user accepts it explicitly (``stimuli compress
  --accept-degenerate``).

Every refusal is a :class:`ScalingFileError` whose message names the file
and the key.

σ3 is always given as the **variance** (L*²), as :mod:`stimuli.reduction.statistics`
and the manifest store it; ``metric_units`` says whether s applies to it or
to its square root (:func:`sigma_metric`).  Without an illumination,
:meth:`Scaling.eps_sigma` is the mean over the file's illuminations of the
capped εσ (the paper's yellow "average" bars, Figure 9, the value its
Section 9 uses), leaving out illuminations whose s is null.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stimuli.errors import UserError
from stimuli.files import atomic_write_text

FORMAT = "btf-reduction-scaling"
#: The version written; 2 added ``degenerate`` and the samples' ``eps_used`` and ``flags``.
VERSION = 2
#: Every version that loads (version 1: no s marked degenerate).
READABLE_VERSIONS = (1, 2)
#: The header keys of the file, in the order they are written; any other key is ``Scaling.extra``.
KEYS = ("format", "version", "criterion_p", "metric", "metric_units", "cap", "object", "s", "degenerate")
#: The paper's cap on εσ (Section 7: 6.0 L* "to preserve correct shadowing effects"); also the
#: value of a file without a ``cap`` key.
DEFAULT_CAP = 6.0
#: How σ3 enters εσ = s·σ: as its square root ("sd", L* like ε) or as the variance itself (L*²).
SIGMA_UNITS = ("sd", "variance")


class ScalingFileError(UserError):
    """A scaling file that cannot be used; the message names the file and the key."""


# --------------------------------------------------------------------------- εσ (Section 7)


def sigma_metric(sigma3_variance, units: str):
    """The σ of εσ = s·σ: √σ3 for ``units = "sd"``, σ3 itself for ``"variance"``.

    Parameters
    ----------
    sigma3_variance : float or array_like
        σ3 as the variance (L*²) of Section 4; NaN (unknown) stays NaN.
    units : {"sd", "variance"}
        The file's ``metric_units`` / the analysis config's ``sigma_units``.

    Returns
    -------
    float or ndarray
        A float for a scalar, an array of the same shape otherwise.
    """
    if units not in SIGMA_UNITS:
        raise ValueError(f"sigma units: expected one of {', '.join(SIGMA_UNITS)}, got {units!r}")
    v = np.asarray(sigma3_variance, float)
    if np.any(v < 0):
        raise ValueError(f"sigma3 is a variance and cannot be negative, got {sigma3_variance!r}")
    m = np.sqrt(v) if units == "sd" else v
    return float(m) if m.ndim == 0 else m


def eps_sigma(s, sigma, cap: float | None = DEFAULT_CAP):
    """εσ = min(s·σ, cap), the threshold the scaling predicts (Section 7); ``cap=None``: uncapped.

    Parameters
    ----------
    s : float or array_like
        The scale of an illumination (NaN: no fit, giving NaN).
    sigma : float or array_like
        σ in the scaling's units (:func:`sigma_metric`); broadcast against ``s``.
    cap : float or None

    Returns
    -------
    float or ndarray
        A float when both inputs are scalars.
    """
    e = np.multiply(s, sigma)
    if cap is not None:
        e = np.minimum(e, cap)
    return float(e) if e.ndim == 0 else e


# --------------------------------------------------------------------------- the file's content


@dataclass(frozen=True)
class Scaling:
    """The per-illumination scale s of εσ = min(s·σ, cap), with what the file carries besides.

    ``s`` maps illumination → s, NaN where the analysis had no fit; ``extra``
    holds the file's other keys in their order; ``path`` is the file it was
    read from ("" for a scaling not read from a file), used in messages;
    ``degenerate`` maps an illumination whose s rests on degenerate inputs to
    the reason (module docstring).
    """

    s: dict
    metric_units: str = "sd"
    cap: float | None = DEFAULT_CAP
    metric: str = "sigma3"
    criterion_p: float = 0.25
    object: str = "sphere"
    extra: dict = field(default_factory=dict, compare=False)
    path: str = field(default="", compare=False)
    degenerate: dict = field(default_factory=dict)

    @property
    def _where(self) -> str:
        return self.path or "scaling"

    def metric_value(self, sigma3_variance: float) -> float:
        """√σ3 or σ3 per ``metric_units`` (:func:`sigma_metric`) of one new BTF's finite σ3 ≥ 0."""
        v = float(sigma3_variance)
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"sigma3 must be a finite variance >= 0, got {sigma3_variance!r}")
        return sigma_metric(v, self.metric_units)

    def s_for(self, illumination: str) -> float:
        """s of ``illumination``; :class:`ScalingFileError` if the file lacks it or has no fit for it."""
        s = self._s(illumination)
        if not math.isfinite(s):
            raise ScalingFileError(f"{self._where}: s.{illumination}: null (the analysis had no fit)")
        return s

    def _s(self, illumination: str) -> float:
        if illumination not in self.s:
            raise ScalingFileError(f"{self._where}: s.{illumination}: no such illumination "
                                   f"(the file has {', '.join(sorted(self.s))})")
        return self.s[illumination]

    def used(self, illumination: str | None = None) -> list[str]:
        """The illuminations whose s a prediction uses: ``illumination``, or every one with a finite s (the mean)."""
        if illumination is not None:
            self._s(illumination)
            return [illumination]
        return [k for k, v in self.s.items() if math.isfinite(v)]

    def check_not_degenerate(self, illumination: str | None = None, hint: str = "") -> None:
        """Refuse a prediction that would use a degenerate s (module docstring).

        Raises
        ------
        ScalingFileError
            Naming the file, each ``s.NAME`` used that is marked degenerate and why, then ``hint``
            (how the caller's user accepts it anyway).
        """
        bad = [k for k in self.used(illumination) if k in self.degenerate]
        if bad:
            why = "; ".join(f"s.{k}: {self.degenerate[k]}" for k in bad)
            raise ScalingFileError(f"{self._where}: degenerate scaling ({why})" + (f"; {hint}" if hint else ""))

    def eps_sigma(self, sigma3_variance: float, illumination: str | None = None) -> float:
        """εσ of a BTF with variance σ3 (L*²) under ``illumination``, or the mean over the file's.

        Under one illumination whose s is null the result is NaN (no prediction; use
        :meth:`s_for` first where a number is needed).  The mean leaves such
        illuminations out; with none left it raises :class:`ScalingFileError`.
        """
        m = self.metric_value(sigma3_variance)
        if illumination is not None:
            return eps_sigma(self._s(illumination), m, self.cap)
        vals = [eps_sigma(s, m, self.cap) for s in self.s.values() if math.isfinite(s)]
        if not vals:
            raise ScalingFileError(f"{self._where}: s: no usable scaling (every illumination is null)")
        return sum(vals) / len(vals)

    def describe(self, sigma3_variance: float, illumination: str | None = None) -> str:
        """One line saying how εσ came about, for reports."""
        unit = "sd σ3" if self.metric_units == "sd" else "σ3"
        m = self.metric_value(sigma3_variance)
        cap = "uncapped" if self.cap is None else f"cap {self.cap:g}"
        which = illumination if illumination is not None else "mean of " + "/".join(sorted(self.s))
        bad = [k for k in self.used(illumination) if k in self.degenerate]
        accepted = f", degenerate s({'/'.join(bad)}) accepted" if bad else ""
        return (f"{Path(self.path).name}: s({which}) x {unit} {m:.3g} -> "
                f"{self.eps_sigma(sigma3_variance, illumination):.3g} ({cap}{accepted})")

    def to_dict(self) -> dict:
        """The file's JSON object: :data:`KEYS` in order (null for a NaN s), then ``extra``."""
        d = {"format": FORMAT, "version": VERSION, "criterion_p": self.criterion_p, "metric": self.metric,
             "metric_units": self.metric_units, "cap": self.cap, "object": self.object,
             "s": {k: (v if math.isfinite(v) else None) for k, v in self.s.items()},
             "degenerate": {k: self.degenerate[k] for k in self.s if k in self.degenerate}}
        d.update(self.extra)
        return d


# --------------------------------------------------------------------------- writing


def dumps(scaling: Scaling) -> str:
    """The file's text: JSON with one-space indent; NaN is never written (it is null).

    The text is checked by the reader's own rules (:func:`from_dict`) before it is
    returned, so that no writer makes a file its reader refuses (every s null, a
    negative s, ...).

    Raises
    ------
    ScalingFileError
        ``scaling`` breaks a reading rule; the message names the key.
    """
    text = json.dumps(scaling.to_dict(), indent=1, allow_nan=False, default=_json_default)
    from_dict(json.loads(text), "scaling to be written")
    return text


def _json_default(o):
    # numpy scalars in ``extra`` (e.g. a σ3 straight from an array) are written as numbers
    if hasattr(o, "item"):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def save_scaling(path, scaling: Scaling) -> Path:
    """Write ``scaling`` to ``path`` atomically (:func:`stimuli.files.atomic_write_text`)."""
    return atomic_write_text(path, dumps(scaling))


# --------------------------------------------------------------------------- reading


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def load_scaling(path) -> Scaling:
    """Read and check a scaling file by the rules of the module docstring.

    Raises
    ------
    ScalingFileError
        The file is missing, unreadable, not JSON, or a key is wrong; the
        message names the file and the key.
    """
    path = Path(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScalingFileError(f"{path}: no such scaling file") from None
    except OSError as e:
        raise ScalingFileError(f"{path}: cannot read scaling file ({e.strerror})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ScalingFileError(f"{path}: not valid JSON ({e})") from None
    return from_dict(d, str(path))


def from_dict(d, path: str) -> Scaling:
    """A :class:`Scaling` from a file's parsed JSON, by the rules of the module docstring;
    ``path`` names the file in messages (and is the Scaling's ``source``)."""
    if not isinstance(d, dict):
        raise ScalingFileError(f"{path}: expected a JSON object")
    if d.get("format") != FORMAT:
        raise ScalingFileError(f"{path}: format: expected {FORMAT!r}, got {d.get('format')!r}")
    version = d.get("version")
    if isinstance(version, bool) or version not in READABLE_VERSIONS:
        raise ScalingFileError(f"{path}: version: expected one of {', '.join(map(str, READABLE_VERSIONS))}, "
                               f"got {version!r}")
    units = d.get("metric_units")
    if units not in SIGMA_UNITS:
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
        raise ScalingFileError(f"{path}: s: no usable scaling (every illumination is null)")
    cap = d.get("cap", DEFAULT_CAP)
    if cap is not None and not (_number(cap) and cap > 0):
        raise ScalingFileError(f"{path}: cap: expected a number > 0 or null, got {cap!r}")
    p = d.get("criterion_p", 0.25)
    if not (_number(p) and 0 < p < 1):
        raise ScalingFileError(f"{path}: criterion_p: expected a probability between 0 and 1, got {p!r}")
    for key, default in (("metric", "sigma3"), ("object", "sphere")):
        if not isinstance(d.get(key, default), str):
            raise ScalingFileError(f"{path}: {key}: expected a string, got {d[key]!r}")
    if version >= 2 and "degenerate" not in d:
        raise ScalingFileError(f"{path}: degenerate: missing (version {version} files name their degenerate s, "
                               "{} for none)")
    deg = d.get("degenerate", {})
    if not isinstance(deg, dict):
        raise ScalingFileError(f"{path}: degenerate: expected an object of illumination -> reason, got {deg!r}")
    for k, v in deg.items():
        if k not in ss:
            raise ScalingFileError(f"{path}: degenerate.{k}: not an illumination of s ({', '.join(ss)})")
        if not (isinstance(v, str) and v.strip()):
            raise ScalingFileError(f"{path}: degenerate.{k}: expected the reason as a non-empty string, got {v!r}")
    return Scaling(ss, units, None if cap is None else float(cap), d.get("metric", "sigma3"), float(p),
                   d.get("object", "sphere"), {k: v for k, v in d.items() if k not in KEYS}, str(path), dict(deg))


__all__ = ["FORMAT", "VERSION", "READABLE_VERSIONS", "KEYS", "DEFAULT_CAP", "SIGMA_UNITS", "ScalingFileError", "sigma_metric",
           "eps_sigma", "Scaling", "dumps", "save_scaling", "load_scaling", "from_dict"]
