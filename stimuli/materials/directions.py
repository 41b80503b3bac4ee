"""Measured illumination and view directions of a BTF.

The Bonn (UBO2003) and UTIA databases sample each hemisphere with 81 directions
(Filip et al. 2008, Section 4 and Figure 3): θ rings 0°, 15°, …, 75° holding
1, 6, 12, 18, 20, 24 directions, φ = 0, 360/n, … on each ring.  Index 0 is the
pole, then ring by ring with φ rising.

Other samplings are just as welcome: every module downstream takes the direction
set a BTF carries (its ``meta.json``, its reader, or a recipe option), never the
81 rings.  :func:`spiral` makes a ring-free set of any size (``"spiral151"`` in
:data:`DIRECTION_SETS`: 151 directions, the count of the Bonn 2014 database's
``L151xV151`` files), which is how the tests run a 151-direction material through
every stage.

A BTF image is addressed by (i, v), illumination and view index; its flat index
is ``m = v * ni + i`` (the paper's Table 2).  Light and view sets may differ
(ni ≠ nv), so every function here takes the direction counts explicitly.

Angles are in degrees at the interface.  The tangent frame is (s, t, n): θ is
measured from n, φ from s towards t, so a unit vector is
``(sin θ cos φ, sin θ sin φ, cos θ)``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Ring elevations (degrees) and direction counts of the 81-direction sampling.
UBO_RING_THETA = (0.0, 15.0, 30.0, 45.0, 60.0, 75.0)
UBO_RING_COUNT = (1, 6, 12, 18, 20, 24)

#: Default view-distance limit η of the substitution (≈ 47°; Section 5).
DEFAULT_ETA = 0.8


@dataclass(frozen=True)
class Directions:
    """An ordered set of directions on the upper hemisphere.

    Parameters
    ----------
    theta, phi : array_like
        Elevation from the normal and azimuth from the s axis, in degrees.
    """

    theta: np.ndarray
    phi: np.ndarray

    def __post_init__(self):
        theta = np.asarray(self.theta, dtype=np.float64).reshape(-1)
        phi = np.asarray(self.phi, dtype=np.float64).reshape(-1)
        if theta.shape != phi.shape:
            raise ValueError(f"theta has {theta.size} entries but phi has {phi.size}")
        if theta.size == 0:
            raise ValueError("a direction set needs at least one direction")
        if np.any(~np.isfinite(theta)) or np.any((theta < 0) | (theta > 90)):
            raise ValueError("theta must lie in [0, 90] degrees")
        theta.flags.writeable = False
        phi.flags.writeable = False
        object.__setattr__(self, "theta", theta)
        object.__setattr__(self, "phi", phi)

    def __len__(self) -> int:
        return self.theta.size

    def __eq__(self, other) -> bool:
        return (isinstance(other, Directions) and len(self) == len(other)
                and np.allclose(self.theta, other.theta) and np.allclose(self.phi, other.phi))

    def __hash__(self):
        return hash((self.theta.tobytes(), self.phi.tobytes()))

    @property
    def vectors(self) -> np.ndarray:
        """Unit vectors, shape ``(n, 3)``, in the tangent frame (s, t, n)."""
        return angles_to_vector(self.theta, self.phi)

    def subset(self, idx) -> "Directions":
        idx = np.asarray(idx, dtype=np.int64)
        return Directions(self.theta[idx], self.phi[idx])

    def index_of(self, theta: float, phi: float, tol: float = 0.5) -> int:
        """Index of the direction (θ, φ) in degrees; ``KeyError`` if absent.

        At the pole every φ names the same direction.
        """
        d = angles_to_vector(np.array([theta]), np.array([phi]))[0]
        cos = self.vectors @ d
        k = int(np.argmax(cos))
        if np.degrees(np.arccos(np.clip(cos[k], -1.0, 1.0))) > tol:
            raise KeyError(f"no direction at theta={theta:g}, phi={phi:g}")
        return k

    def to_dict(self) -> dict:
        return {"theta": self.theta.tolist(), "phi": self.phi.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "Directions":
        return cls(np.asarray(d["theta"]), np.asarray(d["phi"]))


def ubo81() -> Directions:
    """The 81-direction UBO2003/UTIA hemisphere sampling (paper, Figure 3)."""
    theta, phi = [], []
    for t, n in zip(UBO_RING_THETA, UBO_RING_COUNT):
        theta += [t] * n
        phi += list(np.arange(n) * (360.0 / n))
    return Directions(np.array(theta), np.array(phi))


def spiral(n: int, theta_max: float = 75.0) -> Directions:
    """``n`` directions of a Fibonacci (golden-angle) spiral on the cap θ ≤ ``theta_max``.

    Direction k has ``cos θ_k = 1 − (1 − cos θ_max) k / (n − 1)`` (equal steps in cos θ,
    so equal solid angle per direction: the pole first, the last exactly on ``theta_max``)
    and ``φ_k = k · 137.507…°`` (the golden angle) mod 360.  No two share a θ ring, so it
    is the opposite of the UBO rings: a test that passes on it assumes no rings.
    """
    n = int(n)
    if n < 1:
        raise ValueError(f"a spiral needs at least one direction, got {n}")
    k = np.arange(n, dtype=np.float64)
    c = 1.0 - (1.0 - np.cos(np.radians(theta_max))) * k / max(1, n - 1)
    theta = np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))
    golden = 180.0 * (3.0 - np.sqrt(5.0))
    return Directions(theta, (k * golden) % 360.0)


#: The named direction sets a recipe can be synthesised on (``[materials] directions``).
DIRECTION_SETS = {"ubo81": ubo81, "spiral151": lambda: spiral(151)}


def direction_set(name: str, per_ring: int = 0) -> Directions:
    """The named set of :data:`DIRECTION_SETS`, or ``per_ring`` of each θ ring of it
    (0 = all; on a set without shared rings, such as a spiral, every direction is its
    own ring and is kept)."""
    try:
        dirs = DIRECTION_SETS[name]()
    except KeyError:
        raise KeyError(f"unknown direction set {name!r}; known: {', '.join(DIRECTION_SETS)}") from None
    return dirs if per_ring == 0 else ring_subset(dirs, per_ring)


def ring_subset(dirs: Directions, per_ring: int) -> Directions:
    """Every ``len(ring)//per_ring``-th direction of each ring: a small, still
    hemisphere-covering set for tests and previews."""
    keep = []
    for t in np.unique(dirs.theta):
        ring = np.flatnonzero(dirs.theta == t)
        step = max(1, len(ring) // per_ring)
        keep += list(ring[::step][:per_ring])
    return dirs.subset(np.array(keep))


def angles_to_vector(theta, phi) -> np.ndarray:
    """(θ, φ) in degrees → unit vectors ``(..., 3)`` in the frame (s, t, n)."""
    t = np.radians(np.asarray(theta, dtype=np.float64))
    p = np.radians(np.asarray(phi, dtype=np.float64))
    return np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1)


def vector_to_angles(vec) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors ``(..., 3)`` → (θ, φ) in degrees, φ in [0, 360)."""
    v = np.asarray(vec, dtype=np.float64)
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    theta = np.degrees(np.arccos(np.clip(v[..., 2], -1.0, 1.0)))
    phi = np.degrees(np.arctan2(v[..., 1], v[..., 0])) % 360.0
    return theta, phi


def flat_index(i, v, ni: int):
    """Flat image index ``m = v * ni + i`` (Table 2)."""
    return np.asarray(v) * ni + np.asarray(i)


def split_index(m, ni: int):
    """Inverse of :func:`flat_index`: ``m → (i, v)``."""
    m = np.asarray(m)
    return m % ni, m // ni


def hemi_dist(view_a, view_b) -> np.ndarray:
    """``hemiDist``: Euclidean distance of unit view vectors (Section 5).

    Takes arrays of unit vectors ``(..., 3)`` and broadcasts.
    """
    return np.linalg.norm(np.asarray(view_a) - np.asarray(view_b), axis=-1)


def hemi_dist_matrix(views: Directions) -> np.ndarray:
    """``(nv, nv)`` matrix of :func:`hemi_dist`, exactly symmetric."""
    vec = views.vectors
    d = hemi_dist(vec[:, None, :], vec[None, :, :])
    return np.minimum(d, d.T)
