"""How different two stimulus images look: a spatial CIELAB difference (S-CIELAB) pooled over the object.

This is the front end of the computational observer (``experiment simulate
--model image``): it turns a pair of 8-bit sRGB PNGs, *as the display shows
them*, into one number, the pooled visible difference ``d``, which
:mod:`experiment.observers.image` maps to P("yes, I see a difference").

The metric (Zhang and Wandell 1996, "A spatial extension of CIELAB for digital
color image reproduction", SID Digest 27; J. SID 5(1), 1997)
-----------------------------------------------------------------------------
1. **Display decoding.**  8-bit values ``v`` → linear RGB as the calibrated
   display emits them.  Default ``decode="gamma"``: ``v ** 2.2``, the paper's
   NEC 2090UXi "gamma 2.2" (Section 6; docs/architecture.md, "Display": stimuli are sRGB PNGs for a
   gamma-2.2 display and PsychoPy's ``setGamma`` is not called).  ``"srgb"``
   uses the IEC 61966-2-1 curve instead (what FLIP assumes).  The two differ by
   < 0.01 in linear value over the range.  Display white (255, 255, 255) is
   the CIELAB white, Y_n = 1, D65 (the display's 6500 K).
2. **Opponent space** (Poirson and Wandell 1993): linear RGB → XYZ
   (:mod:`stimuli.colour`, the derived sRGB matrix) → O1 (luminance), O2
   (red–green), O3 (blue–yellow) by the matrix of the S-CIELAB reference code
   (``cmatrix('xyz2opp')``, CIE 1931 2°).  Its O2 row reads +0.077 Z; the 1996
   paper prints −0.077, a known typo.
3. **Contrast-sensitivity filtering.**  Each opponent plane is convolved with
   its kernel, a weighted sum of Gaussians ``E_i = k_i exp(−(x² + y²)/s_i²)``,
   each normalised to unit sum, the weighted sum normalised to unit sum
   (so uniform fields are unchanged and S-CIELAB reduces to CIELAB on them).
   Spreads ``s_i`` are in degrees of visual angle, so the kernels depend on the
   display's pixels per degree (:meth:`Display.ppd`; 61.9 for 1600 px across
   40.6 cm at 0.9 m).  Table of Zhang and Wandell 1996:

   ===========  ========================  ======================
   plane        weights                    spreads (deg)
   ===========  ========================  ======================
   luminance    0.921, 0.105, −0.108       0.0283, 0.133, 4.336
   red–green    0.531, 0.330               0.0392, 0.494
   blue–yellow  0.488, 0.371               0.0536, 0.386
   ===========  ========================  ======================

   Chromatic planes are blurred far more than luminance (the eye resolves fine
   colour detail worse), and luminance gets a wide negative lobe (band-pass:
   slow gradients matter less).  A one-pixel checkerboard at 62 px/deg
   (31 cycles/deg) is attenuated about a thousandfold.  Kernels are truncated at
   ``truncate`` spreads (default 2: exp(−4) = 1.8 % of the peak).  The
   reference code truncates at one degree, which turns the 4.3° lobe into a
   local-mean subtraction; we keep the whole lobe (±8.7° at 62 px/deg).
   Outside the image the screen continues with the border pixels (edge
   padding): the dark-grey background of the stimuli.
4. **Back to XYZ, CIELAB, ΔE.**  Filtered opponent planes → XYZ → L*a*b*
   (D65, Y_n = 1) and the CIE 1976 ΔE*ab per pixel, as S-CIELAB defines it.
   ΔE76 rather than ΔE2000: it is the metric S-CIELAB was built and validated
   with, it keeps the difference symmetric and cheap, and the paper's own
   reduction metric is a plain CIELAB L* difference.

Two implementations of step 3 are kept and proved equal in the tests:
:func:`filter_opponent_reference` (the dense 2-D kernel, direct convolution
tap by tap; slow, for small images) and :func:`filter_opponent` (FFT with the
kernel's transfer function built from its separable 1-D factors; float32 by
default).  Cost of the fast one: two real FFT pairs per plane and image on
``(H + 2R)²`` with R = 2 · 4.336° · ppd for luminance (537 px at 62 px/deg)
and R ≈ 0.99° · ppd for the chromatic planes, i.e. O(N log N) in
``(H + 2R)²``; 0.35–0.7 s per 800×800 pair on the shared two-core machine,
where FLIP took 0.4–1.5 s in the same runs (bench/observer.py).

Where to look: the object mask
------------------------------
The question is about "the material covering the two objects", so the
difference is pooled over the object: the pixels where either image differs
from the background colour, dilated by ``mask_margin_deg`` (0.1°) so that the
blur of step 3 spreading a difference across the silhouette still counts.
The background colour is the most frequent colour of the reference's one-pixel
frame; if no colour holds half of the frame there is no uniform background
(e.g. an environment-lit stimulus showing the environment) and every pixel
counts.  A caller may pass its own mask instead.

Pooling: Minkowski summation over visual angle (default)
-------------------------------------------------------
``D = (Σ_i d_i^p · A_px)^(1/p)`` over the mask, ``A_px = 1/ppd²`` the solid
angle of one pixel in deg², so D is in ΔE·deg^(2/p) and does not depend on
the image resolution.  Why Minkowski *summation*: the task is "can you spot
*any* difference", a search of the whole object for a local difference.  If
each small patch is detected independently with a Weibull probability
``1 − exp(−(d_i/a)^p)``, the chance of seeing at least one is
``1 − exp(−Σ(d_i/a)^p) = 1 − exp(−(D/a)^p)``: probability summation (Quick
1974; Graham 1989) gives exactly this D, and p is the local psychometric
slope (3–4 in detection data).  p → ∞ is the maximum (one salient spot
decides), p = 1 the integrated difference; the calibration
(:mod:`analysis.calibration`) fits p.  A large, faint difference spread over
the object and a strong local one can thus be equally visible, and a larger
object shows a uniform degradation more easily.  ``pooling="percentile"``
(default q = 99: the difference that the worst 1 % of the object exceeds; linear
interpolation between order statistics) is
offered as the robust alternative: it ignores the area that differs.

Pooling from a summary
----------------------
:func:`summarise` keeps, per pair, a log-spaced histogram of the per-pixel
differences over the mask (400 bins per decade from 1e-4 to 1e4: ±0.29 % in
d), so any pooling exponent or percentile is evaluated later without looking at
the images again (:mod:`experiment.observers.difference_cache`, the calibration over p).
Pooled values from the summary agree with :func:`pool_map` on the map to
better than 0.3 % (tested).

NVIDIA FLIP as an alternative
-----------------------------
``metric="flip"`` uses ꟻLIP (Andersson et al. 2020, PyPI ``flip-evaluator``)
at the same pixels per degree as the per-pixel map, with the same mask and
pooling.  FLIP models edges and points on top of a CSF-filtered colour
difference but, like S-CIELAB, no contrast masking.  bench/observer.py and the
tests compare the two (rank correlation over a set of distortions).
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np
import scipy.fft as sfft
from scipy import ndimage

from stimuli import colour

#: Bump when anything that changes a per-pixel map or a summary changes (cache key).
VERSION = "1"

#: XYZ → opponent (O1 luminance, O2 red–green, O3 blue–yellow): the S-CIELAB
#: reference code's ``cmatrix('xyz2opp', 2)`` (Poirson and Wandell 1993, CIE 1931 2°).
XYZ_TO_OPP = np.array([[278.7336, 721.8031, -106.5520],
                       [-448.7736, 289.8056, 77.1569],
                       [85.9513, -589.9859, 501.1089]]) / 1000.0
OPP_TO_XYZ = np.linalg.inv(XYZ_TO_OPP)

#: Spatial kernels of Zhang and Wandell 1996: per opponent plane, (weight, spread in degrees)
#: of each Gaussian exp(−r²/s²).
CSF_COMPONENTS: tuple[tuple[tuple[float, float], ...], ...] = (
    ((0.921, 0.0283), (0.105, 0.133), (-0.108, 4.336)),   # luminance
    ((0.531, 0.0392), (0.330, 0.494)),                    # red–green
    ((0.488, 0.0536), (0.371, 0.386)),                    # blue–yellow
)

METRICS = ("scielab", "flip")
DECODES = ("gamma", "srgb")
POOLINGS = ("minkowski", "percentile")

# Summary histogram: log10 bins of the per-pixel difference.
_LOG10_MIN, _LOG10_MAX, _BINS_PER_DECADE = -4.0, 4.0, 400
_NBINS = int((_LOG10_MAX - _LOG10_MIN) * _BINS_PER_DECADE)


# ----------------------------------------------------------------------------- display geometry


@dataclass(frozen=True)
class Display:
    """The display the stimuli are seen on (the paper: 1600 px over 40.6 cm at 0.9 m, gamma 2.2)."""

    viewing_distance_m: float = 0.9
    screen_width_cm: float = 40.6
    screen_width_px: int = 1600
    gamma: float = 2.2

    def ppd(self) -> float:
        """Pixels per degree of visual angle at the screen centre.

        ``ppd = d · (pixels / width) · π / 180`` (small-angle form; the exact
        ``1 / (2 atan(w/2d))`` for one pixel differs by < 1e-7 here); it is the
        formula FLIP uses for its ``vc`` parameters, so both metrics see the same
        geometry.  0.9 m, 1600 px, 40.6 cm → 61.9 px/deg.
        """
        return self.viewing_distance_m * (self.screen_width_px / (self.screen_width_cm / 100.0)) * math.pi / 180.0


@dataclass(frozen=True)
class MetricParams:
    """Everything that determines a per-pixel difference map (and so the cache key).

    Pooling is not here: it is applied to the stored summary (see :func:`pool`).
    """

    metric: str = "scielab"
    ppd: float = 61.9
    decode: str = "gamma"
    gamma: float = 2.2
    truncate: float = 2.0
    mask_margin_deg: float = 0.1

    def __post_init__(self):
        if self.metric not in METRICS:
            raise ValueError(f"metric must be one of {METRICS}, got {self.metric!r}")
        if self.decode not in DECODES:
            raise ValueError(f"decode must be one of {DECODES}, got {self.decode!r}")
        if not (self.ppd > 0 and self.gamma > 0 and self.truncate > 0 and self.mask_margin_deg >= 0):
            raise ValueError(f"ppd, gamma and truncate must be > 0, mask_margin_deg >= 0: {self}")

    def key(self) -> dict:
        """The parameters as a plain dict, with the code version (for cache keys)."""
        d = asdict(self)
        d["version"] = VERSION
        if self.metric == "flip":       # FLIP decodes sRGB itself and has no truncation
            d.pop("decode"), d.pop("gamma"), d.pop("truncate")
        return d


# ----------------------------------------------------------------------------- images


def read_png(path) -> np.ndarray:
    """An 8-bit image as ``(H, W, 3)`` uint8 (grey expanded, alpha dropped)."""
    from PIL import Image
    with Image.open(path) as im:
        a = np.asarray(im.convert("RGB"))
    return a


def _as_unit(img) -> np.ndarray:
    """uint8 → [0, 1] float64; floats are taken as display values in [0, 1]."""
    a = np.asarray(img)
    if a.ndim != 3 or a.shape[-1] != 3:
        raise ValueError(f"expected an (H, W, 3) image, got shape {a.shape}")
    if a.dtype == np.uint8:
        return a.astype(np.float64) / 255.0
    return np.clip(a.astype(np.float64), 0.0, 1.0)


def display_linear(img, decode: str = "gamma", gamma: float = 2.2) -> np.ndarray:
    """Display values (uint8 or [0, 1] floats) → linear RGB the display emits (white = 1)."""
    v = _as_unit(img)
    if decode == "gamma":
        return v ** gamma
    if decode == "srgb":
        return colour.srgb_to_linear(v)
    raise ValueError(f"decode must be one of {DECODES}, got {decode!r}")


def to_opponent(linear_rgb) -> np.ndarray:
    """Linear RGB → (O1, O2, O3) on the last axis."""
    return colour.linear_to_xyz(linear_rgb) @ XYZ_TO_OPP.T


def opponent_to_lab(opp) -> np.ndarray:
    return colour.xyz_to_lab(np.asarray(opp, np.float64) @ OPP_TO_XYZ.T)


# ----------------------------------------------------------------------------- kernels


def kernel_radius(plane: int, ppd: float, truncate: float = 2.0) -> int:
    """Half-width in pixels of the kernel of opponent ``plane``: ``truncate`` × its widest spread."""
    return int(math.ceil(truncate * max(s for _, s in CSF_COMPONENTS[plane]) * ppd))


def _gauss_1d(spread_px: float, radius: int) -> np.ndarray:
    """exp(−t²/s²) for t = −R..R, normalised to unit sum (the 1-D factor of E_i)."""
    t = np.arange(-radius, radius + 1, dtype=np.float64)
    if spread_px < 1e-3:                     # far below a pixel: a delta
        g = (t == 0).astype(np.float64)
    else:
        g = np.exp(-(t / spread_px) ** 2)
    return g / g.sum()


def kernel_2d(plane: int, ppd: float, truncate: float = 2.0) -> np.ndarray:
    """The dense ``(2R+1)²`` kernel of one plane, evaluated directly on the 2-D grid.

    ``Σ_i w_i E_i / Σ_i w_i`` with each ``E_i = exp(−(x² + y²)/s_i²)`` normalised to
    unit sum over the square support (Zhang and Wandell 1996).  Built without the
    separable factorisation on purpose: the reference path must not share the
    fast path's shortcut.
    """
    R = kernel_radius(plane, ppd, truncate)
    y, x = np.mgrid[-R:R + 1, -R:R + 1].astype(np.float64)
    r2 = x * x + y * y
    k = np.zeros_like(r2)
    wsum = 0.0
    for w, s in CSF_COMPONENTS[plane]:
        sp = s * ppd
        e = (r2 == 0).astype(np.float64) if sp < 1e-3 else np.exp(-r2 / (sp * sp))
        k += w * e / e.sum()
        wsum += w
    return k / wsum


def _transfer(plane: int, ppd: float, truncate: float, n0: int, n1: int, dtype) -> np.ndarray:
    """rfft2 of the plane's kernel placed at the origin of an ``n0 × n1`` grid.

    Each Gaussian is separable, so its 2-D transform is the outer product of the
    1-D transforms of its factors (which are real: the kernels are symmetric).
    """
    R = kernel_radius(plane, ppd, truncate)
    H = np.zeros((n0, n1 // 2 + 1), np.float64)
    wsum = 0.0
    for w, s in CSF_COMPONENTS[plane]:
        g = _gauss_1d(s * ppd, R)
        g0 = np.zeros(n0)
        g1 = np.zeros(n1)
        idx = np.arange(-R, R + 1)
        np.add.at(g0, idx % n0, g)
        np.add.at(g1, idx % n1, g)
        H += w * np.outer(np.fft.fft(g0).real, np.fft.rfft(g1).real)
        wsum += w
    return (H / wsum).astype(dtype)


# ----------------------------------------------------------------------------- filtering


def filter_opponent_reference(opp, ppd: float, truncate: float = 2.0) -> np.ndarray:
    """Step 3 by direct 2-D convolution, tap by tap, in float64 (slow; small images only).

    ``opp`` is ``(..., H, W, 3)``; each plane is edge-padded by its kernel radius
    and correlated with its dense kernel (symmetric, so correlation = convolution).
    """
    opp = np.asarray(opp, np.float64)
    H, W = opp.shape[-3:-1]
    out = np.empty_like(opp)
    for c in range(3):
        K = kernel_2d(c, ppd, truncate)
        R = K.shape[0] // 2
        pad = [(0, 0)] * (opp.ndim - 3) + [(R, R), (R, R)]
        P = np.pad(opp[..., c], pad, mode="edge")
        acc = np.zeros(opp.shape[:-1])
        for dy in range(2 * R + 1):
            for dx in range(2 * R + 1):
                if K[dy, dx] != 0.0:
                    acc += K[dy, dx] * P[..., dy:dy + H, dx:dx + W]
        out[..., c] = acc
    return out


def filter_opponent(opp, ppd: float, truncate: float = 2.0, dtype=np.float32, workers: int = -1) -> np.ndarray:
    """Step 3 by FFT: edge-pad each plane by its kernel radius R, multiply by the transfer function.

    The padded plane has side H + 2R; with the kernel centred at the origin the
    circular convolution of the padded plane is exact on the central H × W
    (an output pixel reads only the 2R + 1 samples around it, all inside the
    padded plane), so no further zero padding is needed.  All leading axes
    (e.g. the two images of a pair) share one transform call.
    """
    opp = np.asarray(opp)
    H, W = opp.shape[-3:-1]
    out = np.empty(opp.shape, dtype)
    for c in range(3):
        R = kernel_radius(c, ppd, truncate)
        n0, n1 = sfft.next_fast_len(H + 2 * R, real=True), sfft.next_fast_len(W + 2 * R, real=True)
        pad = [(0, 0)] * (opp.ndim - 3) + [(R, n0 - H - R), (R, n1 - W - R)]
        # Padding beyond H + 2R repeats the edge as well; it is never read by the centre.
        P = np.pad(opp[..., c].astype(dtype, copy=False), pad, mode="edge")
        F = sfft.rfft2(P, workers=workers)
        F *= _transfer(c, ppd, truncate, n0, n1, dtype)
        out[..., c] = sfft.irfft2(F, s=(n0, n1), workers=workers)[..., R:R + H, R:R + W]
    return out


# ----------------------------------------------------------------------------- maps


def scielab_map(reference, test, ppd: float, decode: str = "gamma", gamma: float = 2.2,
                truncate: float = 2.0, implementation: str = "fast", dtype=np.float32) -> np.ndarray:
    """Per-pixel S-CIELAB ΔE*ab (CIE 1976) between two displayed images, ``(H, W)`` float64.

    ``implementation`` is ``"fast"`` (FFT, :func:`filter_opponent`) or
    ``"reference"`` (direct convolution, :func:`filter_opponent_reference`).
    Symmetric in its two images by construction.
    """
    a, b = (to_opponent(display_linear(x, decode, gamma)) for x in (reference, test))
    if a.shape != b.shape:
        raise ValueError(f"images differ in size: {a.shape[:2]} and {b.shape[:2]}")
    both = np.stack([a, b])
    if implementation == "fast":
        f = filter_opponent(both, ppd, truncate, dtype=dtype)
    elif implementation == "reference":
        f = filter_opponent_reference(both, ppd, truncate)
    else:
        raise ValueError(f"implementation must be 'fast' or 'reference', got {implementation!r}")
    lab = opponent_to_lab(f)
    return np.sqrt(np.sum((lab[0] - lab[1]) ** 2, axis=-1))


def flip_map(reference, test, ppd: float) -> np.ndarray:
    """Per-pixel ꟻLIP error in [0, 1] (NVIDIA ``flip-evaluator``, LDR, sRGB input) at ``ppd``."""
    import flip_evaluator
    a, b = (np.ascontiguousarray(_as_unit(x), dtype=np.float32) for x in (reference, test))
    err, _, _ = flip_evaluator.evaluate(a, b, "LDR", inputsRGB=True, applyMagma=False,
                                        computeMeanError=False, parameters={"ppd": float(ppd)})
    return np.asarray(err, np.float64).reshape(a.shape[:2])


def difference_map(reference, test, params: MetricParams, implementation: str = "fast") -> np.ndarray:
    """The per-pixel map of ``params.metric`` between two images."""
    if params.metric == "scielab":
        return scielab_map(reference, test, params.ppd, params.decode, params.gamma, params.truncate,
                           implementation=implementation)
    return flip_map(reference, test, params.ppd)


# ----------------------------------------------------------------------------- mask


def background_colour(img) -> np.ndarray | None:
    """The colour of most of the one-pixel frame, or None when no colour holds half of it."""
    a = np.asarray(img)
    frame = np.concatenate([a[0], a[-1], a[1:-1, 0], a[1:-1, -1]])
    cols, counts = np.unique(frame.reshape(-1, 3), axis=0, return_counts=True)
    best = int(np.argmax(counts))
    return cols[best] if counts[best] * 2 >= len(frame) else None


def object_mask(reference, test, margin_px: int = 0) -> np.ndarray:
    """Pixels where either image differs from the reference's background colour, dilated by ``margin_px``.

    Symmetric in the two images apart from where the background is read (the
    reference frame; the two frames are the same background in every stimulus).
    All pixels when there is no uniform background.
    """
    a, b = np.asarray(reference), np.asarray(test)
    bg = background_colour(a)
    if bg is None:
        return np.ones(a.shape[:2], bool)
    m = np.any(a != bg, axis=-1) | np.any(b != bg, axis=-1)
    if margin_px > 0 and m.any():
        r = margin_px
        y, x = np.mgrid[-r:r + 1, -r:r + 1]
        m = ndimage.binary_dilation(m, structure=(x * x + y * y) <= r * r)
    return m


def margin_pixels(params: MetricParams) -> int:
    return int(round(params.mask_margin_deg * params.ppd))


# ----------------------------------------------------------------------------- summary and pooling


@dataclass(frozen=True)
class DifferenceSummary:
    """What is kept of one pair's per-pixel map: enough to pool it any way later.

    ``counts[j]`` pixels of the mask have ``log10 d`` in bin ``bins[j]`` (400
    per decade from 1e-4, so a bin centre is within 0.29 % of its values);
    ``n_below`` have d < 1e-4 (zeros included; they count in percentiles as 0
    and add nothing visible to a Minkowski sum); d ≥ 1e4 (far beyond any ΔE a
    display can show) falls in the last bin.  ``ppd`` converts pixel counts
    to deg².
    """

    metric: str
    ppd: float
    n_pixels: int
    n_below: int
    bins: tuple[int, ...]            # indices of the non-empty bins
    counts: tuple[int, ...]          # their counts
    max: float
    mean: float
    seconds: float = field(default=0.0, compare=False)   # time the comparison took (not part of equality)
    extra: dict = field(default_factory=dict)

    @classmethod
    def zero(cls, metric: str, ppd: float) -> "DifferenceSummary":
        """The summary of an identical pair (no pixel differs)."""
        return cls(metric, float(ppd), 0, 0, (), (), 0.0, 0.0)

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "DifferenceSummary":
        d = json.loads(text)
        d["bins"], d["counts"] = tuple(d["bins"]), tuple(d["counts"])
        return cls(**d)

    def values(self) -> tuple[np.ndarray, np.ndarray]:
        """(representative d of each non-empty bin — its geometric centre — , count)."""
        b = np.asarray(self.bins, np.float64)
        return 10.0 ** (_LOG10_MIN + (b + 0.5) / _BINS_PER_DECADE), np.asarray(self.counts, np.float64)


def summarise(dmap, mask, ppd: float, metric: str = "scielab", seconds: float = 0.0) -> DifferenceSummary:
    """Histogram the per-pixel map over the mask (see :class:`DifferenceSummary`)."""
    d = np.asarray(dmap, np.float64)[np.asarray(mask, bool)]
    if d.size == 0:
        return DifferenceSummary(metric, float(ppd), 0, 0, (), (), 0.0, 0.0, seconds)
    with np.errstate(divide="ignore"):
        idx = np.floor((np.log10(d) - _LOG10_MIN) * _BINS_PER_DECADE)
    below = ~(idx >= 0)                          # d < 1e-4, zeros and NaN-free
    idx = np.minimum(idx[~below], _NBINS - 1).astype(np.int64)
    cnt = np.bincount(idx, minlength=_NBINS)
    nz = np.flatnonzero(cnt)
    return DifferenceSummary(metric, float(ppd), int(d.size), int(below.sum()),
                             tuple(int(i) for i in nz), tuple(int(c) for c in cnt[nz]),
                             float(d.max()), float(d.mean()), float(seconds))


def _logsumexp(a) -> float:
    a = np.asarray(a, np.float64)
    if a.size == 0:
        return -np.inf
    m = a.max()
    return float(m + np.log(np.exp(a - m).sum()))


def minkowski(values, weights, p: float, ppd: float) -> float:
    """``(Σ w_i d_i^p / ppd²)^(1/p)``, in log space so large p neither overflows nor underflows."""
    v, w = np.asarray(values, np.float64), np.asarray(weights, np.float64)
    keep = (v > 0) & (w > 0)
    if not keep.any():
        return 0.0
    return float(np.exp((_logsumexp(np.log(w[keep]) + p * np.log(v[keep])) - 2.0 * math.log(ppd)) / p))


#: Half the width of a summary bin in natural-log units (a bin spans centre · e^(±this)).
LOG_BIN_HALF = math.log(10.0) / (2 * _BINS_PER_DECADE)


def percentile_from_bins(log_centres, counts, n_zero: float, q: float) -> float:
    """The q-th percentile of a sample held as log-bins (centres, counts) plus n_zero zeros.

    Within the bin that holds the rank, log d is interpolated linearly in the
    cumulative count across the bin, so the value moves smoothly with q (the
    calibration differentiates it).
    """
    lv, w = np.asarray(log_centres, np.float64), np.asarray(counts, np.float64)
    n = w.sum() + n_zero
    rank = q / 100.0 * n
    if n == 0 or lv.size == 0 or rank <= n_zero:
        return 0.0
    c = n_zero + np.cumsum(w)
    i = min(int(np.searchsorted(c, rank, side="left")), lv.size - 1)
    frac = (rank - (c[i] - w[i])) / w[i]
    return float(math.exp(lv[i] - LOG_BIN_HALF + 2 * LOG_BIN_HALF * min(max(frac, 0.0), 1.0)))


def pool(summary: DifferenceSummary, pooling: str = "minkowski", p: float = 4.0, q: float = 99.0) -> float:
    """The pooled difference of a summary (see the module docstring)."""
    if summary.n_pixels == 0 or summary.max == 0.0:
        return 0.0
    v, w = summary.values()
    if pooling == "minkowski":
        return minkowski(v, w, p, summary.ppd)
    if pooling == "percentile":
        return percentile_from_bins(np.log(v), w, summary.n_below, q)
    raise ValueError(f"pooling must be one of {POOLINGS}, got {pooling!r}")


def pool_map(dmap, mask, ppd: float, pooling: str = "minkowski", p: float = 4.0, q: float = 99.0) -> float:
    """The pooled difference computed exactly on the map (what :func:`pool` approximates)."""
    d = np.sort(np.asarray(dmap, np.float64)[np.asarray(mask, bool)])
    if d.size == 0 or d[-1] == 0.0:
        return 0.0
    if pooling == "minkowski":
        return minkowski(d, np.ones_like(d), p, ppd)
    if pooling == "percentile":
        return float(np.percentile(d, q))
    raise ValueError(f"pooling must be one of {POOLINGS}, got {pooling!r}")


# ----------------------------------------------------------------------------- one pair


def compare_images(reference, test, params: MetricParams, mask=None, implementation: str = "fast"):
    """``(map, mask, seconds)`` of one pair of displayed images (uint8 or [0, 1] floats)."""
    t0 = time.perf_counter()
    if mask is None:
        mask = object_mask(reference, test, margin_pixels(params))
    dmap = difference_map(reference, test, params, implementation)
    return dmap, np.asarray(mask, bool), time.perf_counter() - t0


def compare_files(reference_png, test_png, params: MetricParams) -> DifferenceSummary:
    """Read a pair of PNGs and summarise their difference over the object."""
    a, b = read_png(reference_png), read_png(test_png)
    dmap, mask, dt = compare_images(a, b, params)
    return summarise(dmap, mask, params.ppd, params.metric, seconds=dt)


def pooled_difference(reference, test, params: MetricParams, pooling: str = "minkowski", p: float = 4.0,
                      q: float = 99.0, mask=None, implementation: str = "fast") -> float:
    """One call from two images to the pooled difference (exact pooling on the map)."""
    dmap, m, _ = compare_images(reference, test, params, mask, implementation)
    return pool_map(dmap, m, params.ppd, pooling, p, q)
