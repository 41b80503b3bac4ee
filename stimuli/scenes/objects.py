"""Object geometry of the stimuli (Section 6): sphere, tablecloth, Stanford bunny.

Pure numpy triangle meshes with per-vertex positions, normals, UVs and tangent
frames; :func:`to_mitsuba` is the only function that touches Mitsuba (imported
lazily there).

Conventions
-----------
World: right-handed, **y up**, as Mitsuba's ``look_at`` default up vector.  The
*default camera* sits on the +z axis looking towards −z at the origin, so "the
front" of an object faces +z and its "back" faces −z; seams of the UV charts are
put at the back.  Every object is centred on the centre of its bounding box and
scaled so that its largest half-extent is 1 (the unit sphere's size).

Tangent frame (docs/architecture.md, "Orientation"): ``(s, t, n)`` with ``n``
the outward normal, ``s`` the direction of ∂p/∂u orthogonalised against ``n``
and ``t = n × s``, so that ``s × t = n`` (right-handed) and ``t`` points along
increasing ``v`` wherever the UV chart is not mirrored.  All charts here are
orientation-preserving: on every triangle ``(∂p/∂u × ∂p/∂v) · n_geom > 0``
(:func:`mirrored_faces` checks it), i.e. seen from outside with ``u`` to the
right, ``v`` runs up.  Triangles are wound counter-clockwise seen from outside,
so the geometric normal ``(p1 − p0) × (p2 − p0)`` Mitsuba computes points out.
The renderer's shading frame (:func:`shading_frame`) interpolates the vertex normals
and the vertex tangents over each triangle, then makes ``s`` orthogonal to ``n`` and
sets ``t = n × s``: both are continuous across shared edges, so neither the lighting
nor the BTF's azimuths show the facets.  (Mitsuba's own ``sh_frame.s`` is ∂p/∂u of each
triangle, constant over it: on a coarse mesh an anisotropic material then shows every
triangle as a facet of its own.)

UV units: UVs are object-space lengths (after the unit-size normalisation), not
``[0, 1]`` chart coordinates, so that one ``uv_scale`` (BTF tiles per unit UV)
gives square tiles of the same size ``1 / uv_scale`` on every object.  The tile
coordinate of a surface point is ``frac(uv · uv_scale)``; :func:`to_mitsuba`
bakes the scale into Mitsuba's texcoords so that one Mitsuba UV unit is one tile.
The BTF's texel column x grows with u and its row y with v.

Layouts
-------
sphere
    u = longitude ∈ [0, 2π], v = latitude + π/2 ∈ [0, π] (radians = arc lengths on
    the unit sphere).  The front (+z) is at u = π, v = π/2; the seam u = 0 ≡ 2π is
    the back meridian (−z half of the x = 0 plane); v = 0 is the south pole (−y).
tablecloth
    u, v are the flat cloth's own coordinates, u along +x and v along −z (away
    from the camera) on the table top, so the texture follows the cloth and on
    the front drop u runs right and v up.  No seam (one open sheet).
bunny
    a conformal spherical parameterisation (longitude, latitude) of the closed,
    genus-0 mesh: the surface is flowed to a sphere by conformalised mean
    curvature flow, a Möbius map puts its top and bottom vertices at the poles,
    and the seam is the meridian through the back (−z).  Scaled so that the total
    UV area equals the surface area (mean density of tiles as on the sphere).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from stimuli.variant import mitsuba as _pick, upload

#: Default BTF tiles per unit UV: 8 tiles around the sphere's equator, 4 from
#: pole to pole, i.e. a 4 × 4 tile texture over each hemisphere (the paper mapped
#: 256² samples, enlarged to a 1024² texture, onto its sphere).
DEFAULT_UV_SCALE = 4.0 / np.pi

#: The committed bunny mesh (see ``assets/BUNNY_CREDIT.md``).
BUNNY_ASSET = Path(__file__).with_name("assets") / "bunny.npz"

#: Name of the Mitsuba vertex attribute holding :attr:`Mesh.tangents` (:func:`to_mitsuba`).
TANGENT_ATTRIBUTE = "vertex_tangent"

#: Direction towards the default camera; seams face the opposite way.
CAMERA_DIRECTION = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh with a UV chart and per-vertex tangent frames.

    Attributes
    ----------
    name : str
    positions : ndarray, (V, 3) float64
    normals : ndarray, (V, 3) float64
        Unit outward shading normals ``n``.
    uvs : ndarray, (V, 2) float64
        Texture coordinates in object-space length units (module docstring).
    tangents : ndarray, (V, 3) float64
        Unit ``s`` (∂p/∂u orthogonalised against ``n``).
    faces : ndarray, (F, 3) int32
        Counter-clockwise seen from outside.
    uv_scale : float
        BTF tiles per unit UV.
    info : dict
        Layout notes, seam and distortion figures of the generator.
    """

    name: str
    positions: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray
    tangents: np.ndarray
    faces: np.ndarray
    uv_scale: float = DEFAULT_UV_SCALE
    info: dict = field(default_factory=dict)

    @property
    def bitangents(self) -> np.ndarray:
        """Unit ``t = n × s``, (V, 3)."""
        return np.cross(self.normals, self.tangents)

    @property
    def vertex_count(self) -> int:
        return len(self.positions)

    @property
    def face_count(self) -> int:
        return len(self.faces)


# --- generic mesh helpers -----------------------------------------------------

def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def face_frames(positions: np.ndarray, uvs: np.ndarray, faces: np.ndarray):
    """Per-triangle ∂p/∂u, ∂p/∂v and (unnormalised) geometric normal.

    Parameters
    ----------
    positions : (V, 3) array
    uvs : (V, 2) array
    faces : (F, 3) int array

    Returns
    -------
    dp_du, dp_dv, ng : (F, 3) arrays
        ``ng = (p1 − p0) × (p2 − p0)`` (twice the area), as Mitsuba's geometric
        normal.  ``dp_du``/``dp_dv`` solve ``[e1 e2] = [dp_du dp_dv] · [Δuv1 Δuv2]``
        like Mitsuba's ``Mesh::compute_surface_interaction``; zero where the UV
        triangle is degenerate.
    """
    p = positions[faces]
    t = uvs[faces]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    d1, d2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    det = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    inv = np.where(np.abs(det) > 1e-300, 1.0 / np.where(det == 0, 1.0, det), 0.0)[:, None]
    dp_du = (d2[:, 1:2] * e1 - d1[:, 1:2] * e2) * inv
    dp_dv = (-d2[:, 0:1] * e1 + d1[:, 0:1] * e2) * inv
    return dp_du, dp_dv, np.cross(e1, e2)


def mirrored_faces(mesh: Mesh) -> np.ndarray:
    """Indices of triangles whose UV chart is mirrored or degenerate.

    A triangle is fine when ``(∂p/∂u × ∂p/∂v) · n_geom > 0``: then ``t = n × s``
    lies on the side of increasing ``v``, i.e. the texture is not flipped against
    the tangent frame.  All generators here return an empty array.
    """
    du, dv, ng = face_frames(mesh.positions, mesh.uvs, mesh.faces)
    return np.flatnonzero(np.einsum("ij,ij->i", np.cross(du, dv), ng) <= 0)


def vertex_normals(positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (the faces' winding gives the side)."""
    _, _, ng = face_frames(positions, np.zeros((len(positions), 2)), faces)
    n = np.zeros_like(positions)
    for k in range(3):
        np.add.at(n, faces[:, k], ng)
    return _unit(n)


def vertex_tangents(positions, normals, uvs, faces, shared=None) -> np.ndarray:
    """Unit ``s`` per vertex: the area-weighted mean of the faces' ∂p/∂u, made orthogonal to ``n``.

    Weighting ∂p/∂u by the triangle area keeps slivers from dominating; the
    Gram-Schmidt step is the one :func:`shading_frame` applies to the interpolated frame.
    ``shared`` (V,) int, optional: vertices with equal ``shared`` values (copies of one
    point along a UV seam) get one common tangent, the mean over all their faces, so the
    frame stays continuous across the seam.
    """
    du, _, ng = face_frames(positions, uvs, faces)
    w = np.linalg.norm(ng, axis=1, keepdims=True)
    group = np.arange(len(positions)) if shared is None else np.asarray(shared)
    acc = np.zeros((int(group.max(initial=-1)) + 1, 3))
    for k in range(3):
        np.add.at(acc, group[faces[:, k]], _unit(du) * w)
    acc = acc[group]
    s = acc - normals * np.einsum("ij,ij->i", acc, normals)[:, None]
    return _unit(s)


def shading_frame(mesh: Mesh, face: np.ndarray, bary: np.ndarray):
    """The renderer's shading frame ``(s, t, n)`` at points of the mesh (numpy reference).

    ``n`` is the barycentric mean of the vertex normals, normalised; ``s`` the
    barycentric mean of the vertex tangents made orthogonal to ``n`` (Gram-Schmidt),
    and ``t = n × s``.  Both means are continuous across an edge whose vertices
    share normals and tangents, which is what keeps a coarse mesh from showing its
    triangles (:func:`stimuli.render.geometry.smooth_frame` is the drjit version).

    Parameters
    ----------
    mesh : Mesh
    face : (P,) int array
        Triangle of each point.
    bary : (P, 3) array
        Barycentric coordinates of each point in its triangle (vertex order of ``faces``).

    Returns
    -------
    s, t, n : (P, 3) arrays
    """
    f = mesh.faces[np.asarray(face)]
    b = np.asarray(bary, dtype=np.float64)[..., None]
    n = _unit((mesh.normals[f] * b).sum(1))
    s = (mesh.tangents[f] * b).sum(1)
    s = _unit(s - n * np.einsum("ij,ij->i", s, n)[:, None])
    return s, np.cross(n, s), n


def _normalise(positions: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre on the bounding-box centre and scale the largest half-extent to 1."""
    lo, hi = positions.min(0), positions.max(0)
    scale = 2.0 / float(np.max(hi - lo))
    return (positions - 0.5 * (lo + hi)) * scale, scale


def _compact(positions, uvs, faces, *extra):
    """Drop vertices no face uses (and renumber), so buffers hold only real geometry."""
    used = np.unique(faces)
    remap = np.full(len(positions), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return (positions[used], uvs[used], remap[faces].astype(np.int32), *(e[used] for e in extra))


def _grid_faces(nu: int, nv: int) -> np.ndarray:
    """Two CCW-in-UV triangles per cell of an ``(nv+1) × (nu+1)`` vertex grid (row = v)."""
    j, i = np.meshgrid(np.arange(nu), np.arange(nv))
    a = (i * (nu + 1) + j).ravel()
    b, c, d = a + 1, a + nu + 2, a + nu + 1
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]).astype(np.int64)


# --- sphere -------------------------------------------------------------------

def sphere(n_theta: int = 64, n_phi: int = 128, uv_scale: float = DEFAULT_UV_SCALE) -> Mesh:
    """Unit sphere with a longitude/latitude chart whose seam is at the back.

    Parameters
    ----------
    n_theta : int
        Latitude bands (pole to pole), ≥ 2.
    n_phi : int
        Longitude segments, ≥ 3.
    uv_scale : float
        BTF tiles per unit UV (radian).

    Returns
    -------
    Mesh
        ``u = longitude ∈ [0, 2π]`` with the front (+z) at u = π and the seam at
        the back meridian; ``v = latitude + π/2 ∈ [0, π]``, south pole at v = 0.
        Normals, tangents (``s`` = east, ``t`` = north) are analytic.  The seam
        column is duplicated (u = 0 and u = 2π share positions); each pole is
        one vertex per longitude segment, so pole triangles keep a proper UV
        triangle and a defined ``s``.  Distortion is the equirectangular one:
        exact along meridians, horizontal stretch ``1 / cos(latitude)``.
    """
    if n_theta < 2 or n_phi < 3:
        raise ValueError("sphere needs n_theta >= 2 and n_phi >= 3")
    u = np.linspace(0.0, 2.0 * np.pi, n_phi + 1)
    v = np.linspace(0.0, np.pi, n_theta + 1)
    uu, vv = np.meshgrid(u, v)                      # rows = v (south to north)
    alpha, lat = uu - np.pi, vv - 0.5 * np.pi       # alpha = 0 is the front
    pos = np.stack([np.sin(alpha) * np.cos(lat), np.sin(lat), np.cos(alpha) * np.cos(lat)], -1)
    pos[0, :] = [0.0, -1.0, 0.0]                    # exact poles, no round-off wobble
    pos[-1, :] = [0.0, 1.0, 0.0]
    east = np.stack([np.cos(alpha), np.zeros_like(alpha), -np.sin(alpha)], -1)
    uvs = np.stack([uu, vv], -1).reshape(-1, 2)
    pos, east = pos.reshape(-1, 3), east.reshape(-1, 3)

    faces = _grid_faces(n_phi, n_theta)
    # In the first and last band one triangle of each cell has two corners on
    # the pole (zero area): drop it.
    p = pos[faces]
    area = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    faces = faces[area > 1e-12]
    pos, uvs, faces, east = _compact(pos, uvs, faces, east)
    normals = pos.copy()
    return Mesh("sphere", pos, normals, uvs, _unit(east), faces, float(uv_scale), {
        "layout": "u = longitude in [0, 2pi] (front +z at u = pi), v = latitude + pi/2 in [0, pi]",
        "seam": "back meridian u = 0 = 2pi (x = 0, z < 0), duplicated vertices",
        "distortion": "equirectangular: exact along meridians, horizontal stretch 1/cos(latitude)",
    })


# --- tablecloth -----------------------------------------------------------------

def tablecloth(resolution: int = 96, seed: int = 0, uv_scale: float = DEFAULT_UV_SCALE,
               table_radius: float = 0.55, cloth_size: float = 2.4, edge_radius: float = 0.03,
               flare: float = 0.12, table_height: float | None = 0.62) -> Mesh:
    """A square cloth draped over a round table top, hanging down in folds to the floor.

    The drape is procedural and deterministic (no cloth simulation): a material
    point at flat polar coordinates ``(r, φ)`` (cloth centre on the table centre)
    lies on the table top for ``r ≤ R``; beyond, its distance ``d = r − R`` from
    the rim is arc length along a quarter-circle over the rounded table edge
    and then down a slightly flared skirt, so lengths along the drop are kept.
    The ring of cloth at ``r`` is longer (2πr) than the skirt's circle (2πρ0):
    the excess becomes radial folds ``ρ = ρ0 + A(d) (1 + g(φ))`` (``|g| ≤ 1``, so
    the cloth never enters the table) with ``A`` chosen so that the folded ring
    has about the flat ring's length, capped at 0.15 ``ρ0``.  ``g`` is a sum of three integer
    harmonics whose frequencies, phases and weights come from ``seed``.  The
    skirt is a graph over (φ, height), so the cloth never intersects itself.  With a
    ``table_height`` the skirt reaches the floor (``table_height`` below the top) and
    what is left of the cloth lies flat on it, running on outwards: the corners pool on
    the floor, so the table stands on the ground instead of floating over it
    (``info['floor_y']``: the renderer puts a shadow-catching ground there).

    Parameters
    ----------
    resolution : int
        Grid cells per side of the square cloth (vertices: (resolution + 1)²).
    seed : int
        Seed of the fold pattern; equal seeds give identical meshes.
    uv_scale : float
        BTF tiles per unit UV.
    table_radius, cloth_size, edge_radius, flare : float
        Shape before the unit-size normalisation (table top radius, side of the
        square cloth, rounding of the table edge, outward slope of the skirt).
    table_height : float or None
        Floor below the table top, before the normalisation; None: no floor, the
        cloth hangs free.

    Returns
    -------
    Mesh
        UVs are the flat cloth coordinates, scaled with the mesh: ``u`` along
        +x and ``v`` along −z on the table top (see module docstring).
        Distortion: none on the table top; on the skirt, lengths along the drop
        are kept and horizontal lengths are compressed by roughly ``ρ/r`` where
        the folds cannot take up the excess cloth (the corners).
        ``info['table_centre']`` is the centre of the table top (its y is
        ``info['table_top_y']``), ``info['table_radius']`` its radius.  The UV
        scale follows the normalisation, so it differs slightly between seeds.
    """
    if resolution < 4:
        raise ValueError("tablecloth needs resolution >= 4")
    R, L, b = float(table_radius), float(cloth_size), float(edge_radius)
    if not (0 < b < R < L / 2):
        raise ValueError("need 0 < edge_radius < table_radius < cloth_size / 2")
    rng = np.random.default_rng(seed)
    k = np.array([rng.integers(3, 6), rng.integers(7, 12), rng.integers(13, 19)], dtype=float)
    w = np.array([0.35, 1.0, 0.45]) * rng.uniform(0.8, 1.2, 3)
    ph = rng.uniform(0.0, 2.0 * np.pi, 3)
    phi_fine = np.linspace(0.0, 2.0 * np.pi, 4096, endpoint=False)
    g_max = np.abs(np.sin(np.outer(phi_fine, k) + ph) @ w).max()
    w = w / g_max                                           # max |g| = 1
    rms_dg = np.sqrt(np.sum((w * k) ** 2) / 2.0)            # RMS of g'

    n = resolution
    s = np.linspace(0.0, L, n + 1)
    uu, vv = np.meshgrid(s, s)                              # rows = v
    X, Z = uu - L / 2, L / 2 - vv                           # v runs along -z
    r, phi = np.hypot(X, Z), np.arctan2(Z, X)
    d = np.maximum(r - R, 0.0)
    bend = 0.5 * np.pi * b
    beta = np.minimum(d, bend) / b
    drop = np.maximum(d - bend, 0.0)
    rho0 = np.where(d > 0, R + b * np.sin(beta) + flare * drop, r)
    slope = np.sqrt(max(1.0 - flare ** 2, 0.0))
    if table_height is not None:
        if not table_height > b:
            raise ValueError("need table_height > edge_radius")
        # the skirt ends on the floor; the rest runs on flat along it, outwards
        reach = (float(table_height) - b) / slope
        floor = np.maximum(drop - reach, 0.0)
        drop = np.minimum(drop, reach)
        rho0 = np.where(d > 0, R + b * np.sin(beta) + flare * drop + floor, r)
    y = -b * (1.0 - np.cos(beta)) - drop * slope
    g = np.sin(phi[..., None] * k + ph) @ w
    amp = np.minimum(np.sqrt(np.maximum(r ** 2 - rho0 ** 2, 0.0)) / rms_dg, 0.15 * rho0)
    rho = np.where(d > 0, rho0 + amp * (1.0 + g), r)        # folds bulge out: never into the table
    pos = np.stack([rho * np.cos(phi), y, rho * np.sin(phi)], -1).reshape(-1, 3)
    uvs = np.stack([uu, vv], -1).reshape(-1, 2)
    faces = _grid_faces(n, n).astype(np.int32)

    lo, hi = pos.min(0), pos.max(0)
    pos, scale = _normalise(pos)
    uvs = uvs * scale                                       # UV stays a length
    centre = -0.5 * (lo + hi) * scale                       # where the table's centre went
    normals = vertex_normals(pos, faces)
    tangents = vertex_tangents(pos, normals, uvs, faces)
    return Mesh("tablecloth", pos, normals, uvs, tangents, faces, float(uv_scale), {
        "layout": "flat cloth coordinates: u along +x, v along -z on the table top",
        "seam": "none (open sheet)",
        "table_top_y": float(centre[1]),
        **({"floor_y": float((-table_height - 0.5 * (lo[1] + hi[1])) * scale)} if table_height is not None else {}),
        "table_centre": centre,
        "table_radius": R * scale,
        "fold_frequencies": k.astype(int).tolist(),
        "seed": int(seed),
        "distortion": "none on the top; skirt keeps lengths along the drop, horizontal "
                      "compression ~rho/r where folds do not absorb the excess (corners)",
    })


# --- bunny --------------------------------------------------------------------

def load_bunny_asset(path: Path | str = BUNNY_ASSET) -> tuple[np.ndarray, np.ndarray]:
    """Raw ``(positions (V, 3) float64, faces (F, 3) int32)`` of the committed bunny."""
    with np.load(path) as z:
        return z["positions"].astype(np.float64), z["cells"].astype(np.int32)


def _cotan_laplacian(pos: np.ndarray, faces: np.ndarray):
    from scipy import sparse
    V = len(pos)
    rows, cols, vals = [], [], []
    for k in range(3):
        i, j, o = faces[:, (k + 1) % 3], faces[:, (k + 2) % 3], faces[:, k]
        a, c = pos[i] - pos[o], pos[j] - pos[o]
        cot = np.einsum("ij,ij->i", a, c) / np.maximum(np.linalg.norm(np.cross(a, c), axis=1), 1e-300)
        rows += [i, j]
        cols += [j, i]
        vals += [0.5 * cot, 0.5 * cot]
    W = sparse.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(V, V)).tocsr()
    return W - sparse.diags(np.asarray(W.sum(1)).ravel())


def _mass(pos: np.ndarray, faces: np.ndarray):
    from scipy import sparse
    a = 0.5 * np.linalg.norm(np.cross(pos[faces[:, 1]] - pos[faces[:, 0]],
                                      pos[faces[:, 2]] - pos[faces[:, 0]]), axis=1)
    m = np.zeros(len(pos))
    for k in range(3):
        np.add.at(m, faces[:, k], a / 3.0)
    return sparse.diags(m), m


def _spherical_image(pos: np.ndarray, faces: np.ndarray, steps: int, dt: float) -> np.ndarray:
    """Unit vectors: the mesh flowed to a sphere by conformalised mean curvature flow.

    Kazhdan, Solomon and Ben-Chen 2012: implicit steps ``(M_t − dt L_0) x' = M_t x``
    with the *initial* cotangent Laplacian, which converges to a conformal map
    onto the sphere for genus-0 surfaces and does not pinch the ears as plain
    mean curvature flow would.
    """
    from scipy.sparse.linalg import spsolve
    L0 = _cotan_laplacian(pos, faces)
    x = pos.copy()
    for _ in range(steps):
        m = _mass(x, faces)[1]
        x = x - (m[:, None] * x).sum(0) / m.sum()
        x = x / np.sqrt(m.sum())                 # unit area keeps dt meaningful
        M, m = _mass(x, faces)
        x = np.column_stack([spsolve((M - dt * L0).tocsc(), M @ x[:, c]) for c in range(3)])
    m = _mass(x, faces)[1]
    return _unit(x - (m[:, None] * x).sum(0) / m.sum())


def _pole_chart(q: np.ndarray, north: int, south: int):
    """Longitude and latitude of unit vectors ``q`` with ``north``/``south`` sent to the poles.

    Stereographic projection from ``q[north]`` to the plane, a translation that
    moves ``q[south]`` to the origin, and back: a conformal (Möbius) map of the
    sphere, so the chart stays conformal.  Returns ``(lon, lat)`` with ``lon``
    increasing eastwards for the sphere's outward orientation (fixed by the caller).
    """
    a = q[north]
    e1 = _unit(np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 0.0, 1.0]))
    e2 = np.cross(a, e1)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = (q @ e1 + 1j * (q @ e2)) / (1.0 - q @ a)
    w = z - z[south]
    lon = np.angle(w)
    lat = 2.0 * np.arctan(np.abs(w)) - 0.5 * np.pi
    lat[north] = 0.5 * np.pi
    lat[south] = -0.5 * np.pi
    return lon, lat


def bunny(uv_scale: float = DEFAULT_UV_SCALE, flow_steps: int = 12, flow_dt: float = 0.05) -> Mesh:
    """The Stanford bunny with a conformal spherical UV chart, seam at the back.

    Loads :data:`BUNNY_ASSET` (1839 vertices, 3674 triangles, closed, genus 0,
    y up, the head towards −x so the default camera sees it in profile),
    centres and scales it to unit size and parameterises it:

    1. conformalised mean curvature flow maps the surface onto the unit sphere;
    2. a Möbius map sends the bunny's topmost vertex (the tip of an ear) and its
       bottommost vertex to the poles; ``(longitude, latitude)`` is the chart;
    3. longitude 0 is turned to the area-weighted mean longitude of the faces
       that look away from the camera (normal · −z > 0.5), so the seam — the
       cut meridian, plus the two pole vertices — lies at the back; triangles
       crossing it get duplicated vertices with ``u + 2π``, and each pole vertex
       is duplicated per incident triangle (as on the sphere).

    Parameters
    ----------
    uv_scale : float
        BTF tiles per unit UV.
    flow_steps, flow_dt : int, float
        Iterations and step (unit-area time) of the curvature flow.

    Returns
    -------
    Mesh
        ``u ∈ [0, 2π]·k``, ``v ∈ [0, π]·k`` with ``k`` chosen so that UV area
        equals surface area.  The chart is conformal up to the discretisation
        (tiles stay square) but not equiareal: ``info['area_stretch']`` gives
        quantiles of (3-D area / UV area) per triangle, 1 meaning the sphere's
        texel density.  The body stays within about 0.35–4 of it (texture scale
        varies by about 2 in length between the back and the head); the ears,
        long tubes that any conformal map shrinks exponentially, are not
        usable for texture detail: the ear at the north pole gets its few
        tiles wrapped as stripes around it, the other ear is magnified 10²–10⁵
        in area (almost one texel over the whole ear).  Normals are shared across the seam, so shading is smooth.
    """
    raw, faces0 = load_bunny_asset()
    pos0, _ = _normalise(raw)
    n0 = vertex_normals(pos0, faces0)
    q = _spherical_image(pos0, faces0, flow_steps, flow_dt)
    # Poles at the highest (an ear tip) and lowest vertex of the *object*: the
    # conformal flow shrinks the ears to tiny caps, and a cap at a pole gets
    # far more UV area (the chart widens near the poles) than one elsewhere.
    north, south = int(np.argmax(pos0[:, 1])), int(np.argmin(pos0[:, 1]))
    lon, lat = _pole_chart(q, north, south)

    # Orientation: east must be s with s × t = n outward; flip if the chart came out mirrored.
    def signed(lon_):
        t = np.stack([np.unwrap(lon_[faces0], axis=1), lat[faces0]], -1)
        d1, d2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
        return d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    ok = ~np.isin(faces0, [north, south]).any(1)
    if np.sum(signed(lon)[ok] < 0) > np.sum(ok) / 2:
        lon = -lon

    # Seam at the back: centre longitude pi on the camera side.
    ng = np.cross(pos0[faces0[:, 1]] - pos0[faces0[:, 0]], pos0[faces0[:, 2]] - pos0[faces0[:, 0]])
    area = 0.5 * np.linalg.norm(ng, axis=1)
    back = (_unit(ng) @ -CAMERA_DIRECTION > 0.5) & ok
    lf = np.unwrap(lon[faces0[back]], axis=1).mean(1)
    seam = np.angle(np.sum(area[back] * np.exp(1j * lf)))
    u = np.mod(lon - seam, 2.0 * np.pi)
    v = lat + 0.5 * np.pi

    # Cut: per triangle, unwrap u across the seam and give pole vertices the
    # mean u of their neighbours; equal (vertex, u) pairs share one new vertex.
    new_index: dict[tuple[int, float], int] = {}
    src, new_u, faces = [], [], np.empty_like(faces0)
    for f, tri in enumerate(faces0):
        uf = u[tri].copy()
        reg = ~np.isin(tri, [north, south])
        ref = uf[reg]
        if ref.max() - ref.min() > np.pi:
            uf[reg & (uf < np.pi)] += 2.0 * np.pi
        uf[~reg] = uf[reg].mean()
        for c in range(3):
            key = (int(tri[c]), round(float(uf[c]), 12))
            if key not in new_index:
                new_index[key] = len(src)
                src.append(key[0])
                new_u.append(uf[c])
            faces[f, c] = new_index[key]
    src = np.asarray(src)
    pos = pos0[src]
    uvs = np.stack([np.asarray(new_u), v[src]], -1)
    normals = n0[src]

    uv_area = np.abs(face_frames(np.column_stack([uvs, np.zeros(len(uvs))]), uvs, faces)[2][:, 2]) / 2
    k_area = np.sqrt(area.sum() / uv_area.sum())
    uvs = uvs * k_area
    stretch = area / (uv_area * k_area ** 2)
    # Copies of one vertex along the seam share a tangent; the pole copies keep their
    # own (no tangent field is continuous through a pole of the chart).
    shared = np.where(np.isin(src, [north, south]), len(pos0) + np.arange(len(src)), src)
    tangents = vertex_tangents(pos, normals, uvs, faces, shared)
    seam_vertices = np.flatnonzero(np.isin(src, [north, south]) |
                                   np.isin(np.arange(len(src)), _duplicated(src)))
    return Mesh("bunny", pos, normals, uvs, tangents, faces.astype(np.int32), float(uv_scale), {
        "layout": "conformal spherical chart: u = longitude, v = latitude + pi/2, "
                  "scaled so that UV area = surface area",
        "seam": "meridian u = 0 = 2pi at the back (-z) plus the two pole vertices",
        "seam_vertices": seam_vertices,
        "uv_per_radian": float(k_area),
        "source_vertex": src,
        "area_stretch": dict(zip(("p5", "p25", "p50", "p75", "p95"),
                                 np.quantile(stretch, [0.05, 0.25, 0.5, 0.75, 0.95]).round(3).tolist())),
        "distortion": "conformal (angles kept, tiles square); area varies, see area_stretch",
        "credit": "Stanford 3D Scanning Repository, via npm 'bunny' 1.0.1 (public domain)",
    })


def _duplicated(src: np.ndarray) -> np.ndarray:
    """Indices of new vertices whose source vertex was copied more than once."""
    cnt = np.bincount(src)
    return np.flatnonzero(cnt[src] > 1)


# --- Mitsuba ------------------------------------------------------------------

def to_mitsuba(mesh: Mesh, name: str | None = None, uv_scale: float | None = None,
               props=None):
    """Build an ``mi.Mesh`` with the mesh's positions, normals, faces and scaled UVs.

    Mitsuba stores per-vertex data in flat float32 buffers exposed through
    ``mi.traverse``: ``vertex_positions`` (3V), ``vertex_normals`` (3V),
    ``vertex_texcoords`` (2V) and ``faces`` (3F, uint32).  The texcoords written
    are ``uv · uv_scale`` (default ``mesh.uv_scale``), so that one Mitsuba UV unit
    is one BTF tile and ``frac(si.uv)`` is the tile coordinate.  Mitsuba does not
    store tangents: its ``si.sh_frame.s`` is ∂p/∂u of the triangle, constant over it,
    so :attr:`Mesh.tangents` go in as the vertex attribute :data:`TANGENT_ATTRIBUTE`,
    from which the geometry pass builds the frame of :func:`shading_frame`.

    Uses the active Mitsuba variant; with none set it picks the project's JIT
    variant (:func:`stimuli.variant.mitsuba`).
    ``props`` (an ``mi.Properties``, e.g. holding a ``bsdf``) is passed through.
    """
    import mitsuba as mi
    if not mi.variant():
        mi = _pick()[0]
    scale = mesh.uv_scale if uv_scale is None else float(uv_scale)
    args = dict(has_vertex_normals=True, has_vertex_texcoords=True)
    if props is not None:
        args["props"] = props
    m = mi.Mesh(name or mesh.name, mesh.vertex_count, mesh.face_count, **args)
    params = mi.traverse(m)
    params["vertex_positions"] = upload(mi.Float, mesh.positions)
    params["vertex_normals"] = upload(mi.Float, mesh.normals)
    params["vertex_texcoords"] = upload(mi.Float, mesh.uvs * scale)
    params["faces"] = upload(mi.UInt32, mesh.faces, np.uint32)
    params.update()
    # The smooth tangents s go in as a vertex attribute: Mitsuba's own s is ∂p/∂u of each
    # triangle, constant over it, so the BTF's azimuths would jump at every edge.
    m.add_attribute(TANGENT_ATTRIBUTE, 3, upload(mi.Float, mesh.tangents))
    return m
