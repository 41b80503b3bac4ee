"""Environment map → N directional lights by median cut (Debevec 2005).

The paper approximates its environments by "a set of 144 discrete
point-lights [Havran et al. 2005]" (Section 6).  Havran et al. place the lights
by inverse-transform sampling of the map followed by Lloyd relaxation on the
sphere; the design allows Debevec's median cut as the known alternative, and this
module implements **median cut**: it is deterministic, needs no iteration count,
and every light owns a rectangle of the map, so the lights conserve the map's
power exactly by construction.

Algorithm (Debevec 2005, with the changes marked *):

1. Pixel energy ``e = Y(L) · w`` (luminance of linear sRGB times the pixel's
   solid angle from ``stimuli.scenes.envmap.solid_angles``; Debevec's cos-latitude
   scaling of the summed-area table is the same thing).
2. Start with the whole map as one region.  *Split the region of highest energy
   next* (ties: the older region), until there are N regions, so N need not be
   a power of two.  For N = 2^k on a smooth map this is Debevec's level-by-level
   partition; where pixel granularity makes a cut uneven (a bright pixel), the
   heavier half is cut again first instead of lights being spent on the dark half.
3. Cut a region across its longer side, measured as angles on the sphere
   (height ``rows · Δθ``, width ``columns · Δφ · sin θ`` at its middle row), at the
   pixel boundary that divides its energy most evenly (ties: the first).
4. One light per region: RGB ``power = Σ L · w`` over the region — the
   irradiance the region gives a surface facing it, if it were concentrated in one
   direction — and *direction = the normalised energy-weighted mean of the
   pixel directions* (Debevec takes the centroid in image coordinates; the mean
   direction is its spherical counterpart, has no trouble at the poles, and makes
   a region's unoccluded cosine-weighted irradiance exact to first order).

Exactness: the cuts are decided on integer energies (``e`` quantised to 60-bit
fixed point), so the plain-loop reference and the summed-area-table version
make the *same* decisions regardless of summation order, and the tests can
demand identical regions.  Powers sum to ``stimuli.scenes.envmap.total_power`` because
the regions partition the map.

References
----------
P. Debevec, "A median cut algorithm for light probe sampling", SIGGRAPH 2005
posters (and the accompanying technical note).
V. Havran, M. Smyk, G. Krawczyk, K. Myszkowski, H.-P. Seidel, "Interactive
system for dynamic scene lighting using captured video environment maps",
Eurographics Symposium on Rendering 2005.
F. C. Crow, "Summed-area tables for texture mapping", SIGGRAPH 1984.
"""
from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

from stimuli.scenes.envmap import angles, check_envmap, direction, pixel_directions, solid_angles
from stimuli.colour import luminance_y

__all__ = ["EnvLights", "median_cut", "median_cut_reference", "lights_irradiance",
           "map_irradiance", "sphere_normals", "DEFAULT_LIGHTS"]

#: The paper's light count (Section 6).
DEFAULT_LIGHTS = 144

#: Fixed-point scale of the integer energies: the whole map sums to at most 2^60, so
#: 2 × a sum (the cut criterion) stays inside int64.
_ENERGY_BITS = 60


@dataclass(frozen=True)
class EnvLights:
    """N directional lights extracted from an environment map.

    Attributes
    ----------
    directions : (N, 3) float64
        Unit world vectors pointing *towards* each light (the map's convention,
        +Y up).  Mitsuba's ``directional`` emitter wants the opposite.
    power : (N, 3) float64
        Linear RGB ∫ L dω over each light's region: the irradiance on a surface
        facing the light.  Sums to the map's total power.
    regions : (N, 4) int64
        Each light's pixel rectangle ``(y0, y1, x0, x1)``, half-open.
    energy : (N,) int64
        The integer luminance energies the cuts were decided on (lights are sorted
        by it, brightest first).
    """

    directions: np.ndarray
    power: np.ndarray
    regions: np.ndarray
    energy: np.ndarray

    def __len__(self) -> int:
        return len(self.directions)

    def mitsuba_emitters(self, prefix: str = "light") -> dict:
        """The lights as ``mi.load_dict`` entries of ``directional`` emitters (plain
        dicts, so this module needs no Mitsuba).  ``irradiance`` is Mitsuba's "power per
        unit area received by a surface normal to the direction", which is ``power``."""
        return {f"{prefix}{i:03d}": {"type": "directional",
                                     "direction": [float(-c) for c in d],
                                     "irradiance": {"type": "rgb", "value": [float(c) for c in p]}}
                for i, (d, p) in enumerate(zip(self.directions, self.power))}


# --- shared pieces: pixel energies and the cut rules --------------------------------------

def _energies(env):
    """Float pixel energies ``Y · w`` (H, W) and their integer quantisation."""
    h, w = env.shape[:2]
    e = luminance_y(env) * solid_angles(h, w)
    e = np.maximum(e, 0.0)                     # luminance of a saturated blue can dip below 0
    emax = float(e.max(initial=0.0))
    if emax <= 0.0:
        return e, np.zeros(e.shape, np.int64)
    scale = 2.0 ** _ENERGY_BITS / (e.size * emax)
    return e, np.rint(e * scale).astype(np.int64)


def _cut_axis(y0, y1, x0, x1, theta, dphi) -> int:
    """0: cut between rows (θ), 1: cut between columns (φ); across the longer side."""
    if x1 - x0 == 1:
        return 0
    if y1 - y0 == 1:
        return 1
    dtheta = theta[1] - theta[0]
    mid = 0.5 * (theta[y0] + theta[y1 - 1])
    return 1 if (x1 - x0) * dphi * math.sin(mid) >= (y1 - y0) * dtheta else 0


def _validate(env, n):
    env = check_envmap(env)
    n = int(n)
    if n < 1:
        raise ValueError(f"need at least one light, got n={n}")
    if n > env.shape[0] * env.shape[1]:
        raise ValueError(f"cannot make {n} lights from a map of {env.shape[0] * env.shape[1]} pixels")
    return env, n


def _finish(regions, energies):
    """Regions and energies sorted brightest first (ties by position), as arrays."""
    order = sorted(range(len(regions)), key=lambda k: (-energies[k], regions[k][0], regions[k][2]))
    return (np.array([regions[k] for k in order], np.int64).reshape(-1, 4),
            np.array([energies[k] for k in order], np.int64))


def _fallback_direction(sum_e, v_e, sum_w, v_w, region, theta, phi):
    """Energy-weighted mean direction, else solid-angle-weighted, else the region's middle."""
    for s, v in ((sum_e, v_e), (sum_w, v_w)):
        norm = math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
        # A region that wraps the pole (or is all black) can cancel to nothing.
        if s > 0 and norm > 1e-9 * s:
            return [c / norm for c in v]
    y0, y1, x0, x1 = region
    t = 0.5 * (theta[y0] + theta[y1 - 1])
    p = 0.5 * (phi[x0] + phi[x1 - 1])
    return list(direction(t, p))


# --- reference: plain loops ----------------------------------------------------------

def median_cut_reference(env, n: int = DEFAULT_LIGHTS) -> EnvLights:
    """Median cut to ``n`` lights with plain Python loops (module docstring).

    Slow (every split re-sums its region pixel by pixel); it exists to prove
    ``median_cut`` right.  Same decisions, same regions, same lights.
    """
    env, n = _validate(env, n)
    h, w = env.shape[:2]
    theta, phi = angles(h, w)
    dphi = 2.0 * math.pi / w
    e_f, q = _energies(env)
    q = q.tolist()

    def total(y0, y1, x0, x1):
        s = 0
        for y in range(y0, y1):
            for x in range(x0, x1):
                s += q[y][x]
        return s

    heap, final, seq = [(-total(0, h, 0, w), 0, (0, h, 0, w))], [], 1
    while len(heap) + len(final) < n:
        if not heap:                                    # only single pixels left
            raise ValueError(f"cannot make {n} lights from this map")
        neg_e, _, (y0, y1, x0, x1) = heapq.heappop(heap)
        if y1 - y0 == 1 and x1 - x0 == 1:
            final.append((-neg_e, (y0, y1, x0, x1)))
            continue
        e_tot = -neg_e
        axis = _cut_axis(y0, y1, x0, x1, theta, dphi)
        a0, a1 = (y0, y1) if axis == 0 else (x0, x1)
        marg = []
        for k in range(a0, a1):                          # energy of each slice across the axis
            s = 0
            if axis == 0:
                for x in range(x0, x1):
                    s += q[k][x]
            else:
                for y in range(y0, y1):
                    s += q[y][k]
            marg.append(s)
        if e_tot == 0:
            cut = (a1 - a0) // 2
        else:
            best, cut, left = None, 1, 0
            for c in range(1, a1 - a0):
                left += marg[c - 1]
                d = abs(2 * left - e_tot)
                if best is None or d < best:
                    best, cut = d, c
        left = sum(marg[:cut])
        if axis == 0:
            parts = ((y0, y0 + cut, x0, x1), (y0 + cut, y1, x0, x1))
        else:
            parts = ((y0, y1, x0, x0 + cut), (y0, y1, x0 + cut, x1))
        for part, e in zip(parts, (left, e_tot - left)):
            heapq.heappush(heap, (-e, seq, part))
            seq += 1
    regions = [r for _, _, r in heap] + [r for _, r in final]
    energies = [-ne for ne, _, _ in heap] + [e for e, _ in final]
    regions, energies = _finish(regions, energies)

    env64 = env.astype(np.float64).tolist()
    wts = solid_angles(h, w).tolist()
    dirs = pixel_directions(h, w).tolist()
    e_l = e_f.tolist()
    out_d, out_p = [], []
    for reg in regions.tolist():
        y0, y1, x0, x1 = reg
        p = [0.0, 0.0, 0.0]
        v_e, v_w = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        s_e = s_w = 0.0
        for y in range(y0, y1):
            for x in range(x0, x1):
                ww, ee, dd, L = wts[y][x], e_l[y][x], dirs[y][x], env64[y][x]
                for c in range(3):
                    p[c] += L[c] * ww
                    v_e[c] += ee * dd[c]
                    v_w[c] += ww * dd[c]
                s_e += ee
                s_w += ww
        out_p.append(p)
        out_d.append(_fallback_direction(s_e, v_e, s_w, v_w, reg, theta, phi))
    return EnvLights(np.array(out_d, np.float64).reshape(-1, 3), np.array(out_p, np.float64).reshape(-1, 3),
                     regions, energies)


# --- fast: summed-area table ------------------------------------------------------

def median_cut(env, n: int = DEFAULT_LIGHTS) -> EnvLights:
    """Median cut of a lat-long map to ``n`` directional lights (Debevec 2005).

    Parameters
    ----------
    env : (H, 2H, 3) array
        Linear RGB radiance in the ``stimuli.scenes.envmap`` convention.
    n : int
        Number of lights (any 1 ≤ n ≤ H·W; default 144, the paper's count).

    Returns
    -------
    EnvLights
        Directions, RGB powers (summing to ``total_power(env)``), regions, energies.

    Notes
    -----
    Cost: one int64 summed-area table (O(HW)), then each of the n − 1 cuts is a
    vectorised scan of the region's side, O(n log n + Σ sides); the lights'
    sums are one ``bincount`` pass over a region-label image, O(HW).  Equal to
    ``median_cut_reference`` (tests).
    """
    env, n = _validate(env, n)
    h, w = env.shape[:2]
    theta, phi = angles(h, w)
    dphi = 2.0 * math.pi / w
    e_f, q = _energies(env)
    sat = np.zeros((h + 1, w + 1), np.int64)
    sat[1:, 1:] = q.cumsum(axis=0).cumsum(axis=1)

    def rect(y0, y1, x0, x1):
        return int(sat[y1, x1] - sat[y0, x1] - sat[y1, x0] + sat[y0, x0])

    heap, final, seq = [(-rect(0, h, 0, w), 0, (0, h, 0, w))], [], 1
    while len(heap) + len(final) < n:
        if not heap:
            raise ValueError(f"cannot make {n} lights from this map")
        neg_e, _, (y0, y1, x0, x1) = heapq.heappop(heap)
        if y1 - y0 == 1 and x1 - x0 == 1:
            final.append((-neg_e, (y0, y1, x0, x1)))
            continue
        e_tot = -neg_e
        axis = _cut_axis(y0, y1, x0, x1, theta, dphi)
        if axis == 0:
            k = np.arange(y0 + 1, y1)
            left = sat[k, x1] - sat[k, x0] - (sat[y0, x1] - sat[y0, x0])
        else:
            k = np.arange(x0 + 1, x1)
            left = sat[y1, k] - sat[y0, k] - (sat[y1, x0] - sat[y0, x0])
        # argmin returns the first minimum, the reference's tie-break.
        cut = (len(k) + 1) // 2 if e_tot == 0 else int(np.argmin(np.abs(2 * left - e_tot))) + 1
        lo = int(left[cut - 1])
        if axis == 0:
            parts = ((y0, y0 + cut, x0, x1), (y0 + cut, y1, x0, x1))
        else:
            parts = ((y0, y1, x0, x0 + cut), (y0, y1, x0 + cut, x1))
        for part, e in zip(parts, (lo, e_tot - lo)):
            heapq.heappush(heap, (-e, seq, part))
            seq += 1
    regions = [r for _, _, r in heap] + [r for _, r in final]
    energies = [-ne for ne, _, _ in heap] + [e for e, _ in final]
    regions, energies = _finish(regions, energies)

    label = np.empty((h, w), np.int64)
    for i, (y0, y1, x0, x1) in enumerate(regions.tolist()):
        label[y0:y1, x0:x1] = i
    label = label.ravel()
    nl = len(regions)
    wts = solid_angles(h, w).ravel()
    dirs = pixel_directions(h, w).reshape(-1, 3)
    e_r = e_f.ravel()
    L = env.reshape(-1, 3).astype(np.float64)

    def per_region(values):
        return np.bincount(label, weights=values, minlength=nl)

    power = np.stack([per_region(L[:, c] * wts) for c in range(3)], axis=1)
    s_e, s_w = per_region(e_r), per_region(wts)
    v_e = np.stack([per_region(e_r * dirs[:, c]) for c in range(3)], axis=1)
    v_w = np.stack([per_region(wts * dirs[:, c]) for c in range(3)], axis=1)
    norm_e = np.linalg.norm(v_e, axis=1)
    dirs_out = v_e / np.where(norm_e > 0, norm_e, 1.0)[:, None]
    odd = ~((s_e > 0) & (norm_e > 1e-9 * s_e))
    for i in np.flatnonzero(odd):                       # rare: black or pole-wrapping regions
        dirs_out[i] = _fallback_direction(s_e[i], v_e[i], s_w[i], v_w[i], regions[i], theta, phi)
    return EnvLights(dirs_out, power, regions, energies)


# --- irradiance ----------------------------------------------------------------------

def lights_irradiance(lights, normals) -> np.ndarray:
    """Irradiance Σ_l power_l · max(0, n · ω_l) of the lights on unit normals ``(..., 3)``
    → RGB ``(..., 3)``.  ``lights`` is an ``EnvLights`` or ``(directions, power)``."""
    d, p = (lights.directions, lights.power) if isinstance(lights, EnvLights) else lights
    n = np.asarray(normals, np.float64)
    return np.maximum(n @ np.asarray(d, np.float64).T, 0.0) @ np.asarray(p, np.float64)


def map_irradiance(env, normals, chunk_elements: int = 1 << 22) -> np.ndarray:
    """Irradiance ∫ L(ω) max(0, n · ω) dω of the map on unit normals ``(..., 3)`` → RGB
    ``(..., 3)``, by the map's own quadrature (every pixel a light of power L · w).

    This is the N = H·W limit of the median cut, so it is what the lights converge
    to; against Mitsuba's bilinear map it is exact up to the cosine's curvature
    inside one pixel.  Computed in chunks of normals to bound memory.
    """
    env = check_envmap(env)
    h, w = env.shape[:2]
    dirs = pixel_directions(h, w).reshape(-1, 3)
    lw = env.reshape(-1, 3).astype(np.float64) * solid_angles(h, w).reshape(-1, 1)
    n = np.asarray(normals, np.float64)
    flat = n.reshape(-1, 3)
    out = np.empty((len(flat), 3))
    step = max(1, chunk_elements // len(dirs))
    for s in range(0, len(flat), step):
        out[s:s + step] = np.maximum(flat[s:s + step] @ dirs.T, 0.0) @ lw
    return out.reshape(n.shape)


def sphere_normals(k: int) -> np.ndarray:
    """``k`` nearly uniform unit normals on the sphere (Fibonacci spiral), ``(k, 3)``."""
    i = np.arange(k) + 0.5
    y = 1.0 - 2.0 * i / k
    r = np.sqrt(np.maximum(0.0, 1.0 - y * y))
    a = i * math.pi * (3.0 - math.sqrt(5.0))
    return np.stack([r * np.cos(a), y, r * np.sin(a)], axis=1)
