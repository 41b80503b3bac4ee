"""Geometry of the stimulus objects (stimuli.scenes.objects): charts, frames, seams, assets."""
import numpy as np
import pytest

from stimuli.scenes import objects as o


@pytest.fixture(scope="module")
def meshes():
    return {"sphere": o.sphere(12, 24), "tablecloth": o.tablecloth(40, seed=3), "bunny": o.bunny()}


def _edges(faces):
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return e


def _weld(mesh):
    """Faces re-indexed on unique positions, so that seam/pole copies count as one vertex."""
    _, inv = np.unique(mesh.positions.round(9), axis=0, return_inverse=True)
    return inv.ravel()[mesh.faces]


def _assert_closed_oriented(faces):
    e = _edges(faces)
    _, cnt = np.unique(np.sort(e, 1), axis=0, return_counts=True)
    assert np.all(cnt == 2), "every edge is shared by exactly two triangles"
    _, dcnt = np.unique(e, axis=0, return_counts=True)
    assert np.all(dcnt == 1), "neighbours traverse a shared edge in opposite directions"


@pytest.mark.parametrize("name", ["sphere", "tablecloth", "bunny"])
def test_frames_unit_orthogonal_right_handed(meshes, name):
    m = meshes[name]
    s, t, n = m.tangents, m.bitangents, m.normals
    for a in (s, t, n):
        np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1.0, atol=1e-9)
    for a, b in ((s, t), (s, n), (t, n)):
        assert np.abs(np.einsum("ij,ij->i", a, b)).max() < 1e-9
    np.testing.assert_allclose(np.cross(s, t), n, atol=1e-9)     # s × t = n


@pytest.mark.parametrize("name", ["sphere", "tablecloth", "bunny"])
def test_no_mirrored_chart_and_outward_winding(meshes, name):
    m = meshes[name]
    assert o.mirrored_faces(m).size == 0
    du, dv, ng = o.face_frames(m.positions, m.uvs, m.faces)
    fn = m.normals[m.faces].mean(1)
    assert np.all(np.einsum("ij,ij->i", ng, fn) > 0), "winding agrees with the shading normals"
    # t = n × s points along +∂p/∂v and s along +∂p/∂u on every triangle
    fs, ft = m.tangents[m.faces].mean(1), m.bitangents[m.faces].mean(1)
    assert np.all(np.einsum("ij,ij->i", ft, dv) > 0)
    assert np.all(np.einsum("ij,ij->i", fs, du) > 0)


def test_sphere_closed_outward_and_layout():
    m = o.sphere(12, 24)
    _assert_closed_oriented(_weld(m))
    np.testing.assert_allclose(np.linalg.norm(m.positions, axis=1), 1.0, atol=1e-12)
    assert np.all(np.einsum("ij,ij->i", m.normals, m.positions) > 0)
    assert m.uvs[:, 0].min() == 0.0 and np.isclose(m.uvs[:, 0].max(), 2 * np.pi)
    assert m.uvs[:, 1].min() == 0.0 and np.isclose(m.uvs[:, 1].max(), np.pi)
    # the front (+z) sits at the chart centre, with s = +x and t = +y there
    i = np.argmax(m.positions[:, 2])
    np.testing.assert_allclose(m.uvs[i], [np.pi, np.pi / 2], atol=1e-12)
    np.testing.assert_allclose(m.tangents[i], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(m.bitangents[i], [0, 1, 0], atol=1e-12)
    # the poles are at v = 0 (south, -y) and v = pi (north)
    assert np.all(m.positions[m.uvs[:, 1] == 0, 1] == -1.0)
    assert np.all(m.positions[m.uvs[:, 1] == np.pi, 1] == 1.0)


def test_sphere_tangents_match_mesh_derivatives():
    m = o.sphere(24, 48)
    num = o.vertex_tangents(m.positions, m.normals, m.uvs, m.faces)
    away = np.abs(m.positions[:, 1]) < 0.9           # poles: one-sided estimates
    # (seam columns see the faces of one side only, hence not exact there)
    assert np.einsum("ij,ij->i", num[away], m.tangents[away]).min() > 0.995


def test_sphere_seam_faces_away_from_camera():
    m = o.sphere(12, 24)
    seam = (m.uvs[:, 0] == 0) | np.isclose(m.uvs[:, 0], 2 * np.pi)
    poles = np.abs(m.positions[:, 1]) == 1.0
    p = m.positions[seam & ~poles]
    assert len(p) > 0
    assert np.all(p @ o.CAMERA_DIRECTION < 0) and np.allclose(p[:, 0], 0, atol=1e-12)
    # the seam is a real cut: u = 0 and u = 2π copies share positions
    a = m.positions[(m.uvs[:, 0] == 0) & ~poles]
    b = m.positions[np.isclose(m.uvs[:, 0], 2 * np.pi) & ~poles]
    np.testing.assert_allclose(a, b, atol=1e-12)


def test_tablecloth_deterministic_and_seeded():
    a, b, c = o.tablecloth(24, seed=5), o.tablecloth(24, seed=5), o.tablecloth(24, seed=6)
    for f in ("positions", "normals", "uvs", "tangents", "faces"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert not np.allclose(a.positions, c.positions)
    # UVs are the flat cloth's, up to the unit-size normalisation
    np.testing.assert_allclose(a.uvs / a.uvs.max(), c.uvs / c.uvs.max(), atol=1e-12)


def test_tablecloth_drapes(meshes):
    m = meshes["tablecloth"]
    top = m.info["table_top_y"]
    n = int(round(np.sqrt(m.vertex_count))) - 1
    grid = m.positions.reshape(n + 1, n + 1, 3)
    edge = np.concatenate([grid[0], grid[-1], grid[:, 0], grid[:, -1]])
    assert np.all(edge[:, 1] < top - 0.3), "the hem hangs well below the table top"
    c = m.info["table_centre"]
    on_top = np.hypot(m.positions[:, 0] - c[0], m.positions[:, 2] - c[2]) < 0.75 * m.info["table_radius"]
    assert on_top.sum() > 0 and np.allclose(m.positions[on_top, 1], top)
    np.testing.assert_allclose(m.normals[on_top], [[0, 1, 0]] * on_top.sum(), atol=1e-9)
    # nothing below the top lies inside the table's footprint
    below = m.positions[:, 1] < top - 1e-9
    assert np.all(np.hypot(m.positions[below, 0] - c[0], m.positions[below, 2] - c[2])
                  >= m.info["table_radius"] - 1e-9)
    # texture follows the cloth: the flat chart is the square [0, side]², u along +x on the top
    side = m.uvs.max()
    assert m.uvs.min() == 0.0 and np.isclose(m.uvs[:, 0].max(), side) and np.isclose(m.uvs[:, 1].max(), side)
    np.testing.assert_allclose(m.tangents[on_top], [[1, 0, 0]] * on_top.sum(), atol=1e-9)
    np.testing.assert_allclose(m.bitangents[on_top], [[0, 0, -1]] * on_top.sum(), atol=1e-9)
    # folds: the hem is not a circle
    r = np.hypot(edge[:, 0], edge[:, 2])
    assert r.std() > 0.02
    assert np.abs(m.positions).max() <= 1.0 + 1e-12


def test_bunny_asset_as_given():
    pos, faces = o.load_bunny_asset()
    assert pos.shape == (1839, 3) and faces.shape == (3674, 3)
    assert faces.min() == 0 and faces.max() == 1838
    _assert_closed_oriented(faces)
    # counter-clockwise seen from outside: positive enclosed volume
    vol = np.einsum("ij,ij->i", pos[faces[:, 0]], np.cross(pos[faces[:, 1]], pos[faces[:, 2]])).sum() / 6
    assert vol > 0


def test_bunny_mesh(meshes):
    m = meshes["bunny"]
    raw, faces0 = o.load_bunny_asset()
    src = m.info["source_vertex"]
    assert m.face_count == 3674 and 1839 < m.vertex_count < 1839 + 200
    np.testing.assert_array_equal(src[m.faces], faces0)        # only vertex copies were added
    _assert_closed_oriented(src[m.faces])
    lo, hi = m.positions.min(0), m.positions.max(0)
    np.testing.assert_allclose(0.5 * (lo + hi), 0, atol=1e-12)
    assert np.isclose(np.max(hi - lo), 2.0)
    # unit size is a similarity of the asset
    scale = 2.0 / np.max(raw.max(0) - raw.min(0))
    np.testing.assert_allclose(m.positions - m.positions[0], (raw[src] - raw[src[0]]) * scale, atol=1e-12)
    # UV area equals surface area
    du, dv, ng = o.face_frames(m.positions, m.uvs, m.faces)
    t = m.uvs[m.faces]
    d1, d2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    uv_area = 0.5 * np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    assert np.isclose(uv_area.sum(), 0.5 * np.linalg.norm(ng, axis=1).sum())
    k = m.info["uv_per_radian"]
    # u: longitude in [0, 2π), plus 2π on the far side of seam-crossing triangles
    assert m.uvs.min() >= 0 and m.uvs[:, 0].max() <= 3 * np.pi * k
    assert np.isclose(m.uvs[:, 1].min(), 0) and np.isclose(m.uvs[:, 1].max(), np.pi * k)


def test_bunny_seam_faces_away_from_camera(meshes):
    m = meshes["bunny"]
    seam = m.info["seam_vertices"]
    assert len(seam) > 10
    assert np.all(m.positions[seam] @ o.CAMERA_DIRECTION < 0)
    assert np.all(m.normals[seam] @ o.CAMERA_DIRECTION < 0)
    # copies of one source vertex share position and normal (smooth across the seam)
    src = m.info["source_vertex"]
    np.testing.assert_array_equal(m.positions, m.positions[np.unique(src, return_index=True)[1]][src])


def test_to_mitsuba_sphere_intersection_matches_numpy():
    mi = pytest.importorskip("mitsuba")
    from stimuli.variant import mitsuba
    try:
        mi, dr = mitsuba()
    except RuntimeError as e:
        pytest.skip(str(e))
    m = o.sphere(16, 32, uv_scale=2.0)
    shape = o.to_mitsuba(m)
    np.testing.assert_allclose(np.array(shape.vertex_texcoords_buffer()).reshape(-1, 2),
                               m.uvs * 2.0, atol=1e-5)
    np.testing.assert_allclose(np.array(shape.vertex_normals_buffer()).reshape(-1, 3),
                               m.normals, atol=1e-6)
    scene = mi.load_dict({"type": "scene", "obj": shape})
    # the centre of the default view, and one off-centre ray
    x, y = np.array([0.0, 0.31]), np.array([0.0, -0.22])
    si = scene.ray_intersect(mi.Ray3f(mi.Point3f(x, y, [5.0, 5.0]), mi.Vector3f(0, 0, -1)))
    assert np.all(np.array(si.is_valid()))
    p = np.array(si.p).T
    uv = np.array(si.uv).T / 2.0
    # uv follows the numpy chart: longitude/latitude of the hit (front at u = pi)
    lon = np.arctan2(p[:, 0], p[:, 2]) + np.pi
    lat = np.arcsin(np.clip(p[:, 1] / np.linalg.norm(p, axis=1), -1, 1)) + np.pi / 2
    np.testing.assert_allclose(uv, np.stack([lon, lat], 1), atol=2e-2)
    np.testing.assert_allclose(uv[0], [np.pi, np.pi / 2], atol=1e-5)
    # Mitsuba's frame equals the numpy one interpolated in the hit triangle
    prim = np.array(si.prim_index)
    tri = m.faces[prim]
    P = m.positions[tri]
    # barycentrics of the hit in its triangle
    e1, e2, q = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0], p - P[:, 0]
    d00, d01, d11 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    d20, d21 = (q * e1).sum(1), (q * e2).sum(1)
    den = d00 * d11 - d01 * d01
    b1, b2 = (d11 * d20 - d01 * d21) / den, (d00 * d21 - d01 * d20) / den
    w = np.stack([1 - b1 - b2, b1, b2], 1)[..., None]
    n_np = o._unit((m.normals[tri] * w).sum(1))
    du, _, _ = o.face_frames(m.positions, m.uvs * 2.0, m.faces)
    s_np = o._unit(du[prim] - n_np * (du[prim] * n_np).sum(1, keepdims=True))
    sh_s, sh_t, sh_n = (np.array(a).T for a in (si.sh_frame.s, si.sh_frame.t, si.sh_frame.n))
    np.testing.assert_allclose(sh_n, n_np, atol=1e-5)
    np.testing.assert_allclose(sh_s, s_np, atol=1e-4)
    np.testing.assert_allclose(sh_t, np.cross(n_np, s_np), atol=1e-4)
    # and with the per-vertex tangents (interpolation inside the triangle differs slightly)
    s_vert = o._unit((m.tangents[tri] * w).sum(1))
    assert np.einsum("ij,ij->i", sh_s, s_vert).min() > 0.99
    np.testing.assert_allclose(sh_s[0], [1, 0, 0], atol=1e-3)     # s = +x at the front
    np.testing.assert_allclose(o._unit(np.array(si.dp_du).T), o._unit(du[prim]), atol=1e-4)


def _shared_edges(m, src):
    """(face a, face b, vertex i, vertex j) per edge shared by two faces, vertices given as
    indices into the mesh (each face's own copies), matched through their sources ``src``."""
    f = m.faces
    rows = []
    for k in range(3):
        a, b = f[:, k], f[:, (k + 1) % 3]
        rows.append(np.stack([np.arange(len(f)), a, b, src[a], src[b]], 1))
    e = np.concatenate(rows)
    key = np.sort(e[:, 3:], 1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    e, key = e[order], key[order]
    same = np.all(key[1:] == key[:-1], axis=1)
    i = np.flatnonzero(same)
    return e[i], e[i + 1]


def _frame_at(m, face, verts, weights):
    """shading_frame at the point sum(weights * vertex) of each face."""
    bary = np.zeros((len(face), 3))
    for vk, w in zip(verts, weights):
        bary += (m.faces[face] == vk[:, None]) * w[:, None]
    return o.shading_frame(m, face, bary)


def _at_pole(m, verts):
    """Rows of ``verts`` touching a pole of the bunny's chart (v = 0 or v = max)."""
    v = m.uvs[:, 1]
    pole = np.isclose(v, 0) | np.isclose(v, v.max())
    return pole[verts].any(1)


def test_bunny_shading_frame_continuous_across_shared_edges(meshes):
    """Issue 14, item 4: along every edge two bunny triangles share (seam copies included),
    the shading normal and tangent computed from either triangle agree, so shading cannot
    show the triangles (the tangent is undefined only at the two poles of the chart)."""
    m = meshes["bunny"]
    src = m.info["source_vertex"]
    ea, eb = _shared_edges(m, src)
    assert len(ea) == 3674 * 3 // 2
    # the same edge point seen from face a (its vertices ea[:,1], ea[:,2]) and from face b,
    # whose copies of those source vertices may be other indices (the seam)
    flip = eb[:, 3] != ea[:, 3]
    vb1 = np.where(flip, eb[:, 2], eb[:, 1])
    vb2 = np.where(flip, eb[:, 1], eb[:, 2])
    for t in (0.5, 0.2):
        wa = (np.full(len(ea), 1 - t), np.full(len(ea), t))
        sa, _, na = _frame_at(m, ea[:, 0], (ea[:, 1], ea[:, 2]), wa)
        sb, _, nb = _frame_at(m, eb[:, 0], (vb1, vb2), wa)
        np.testing.assert_allclose(na, nb, atol=1e-12)
        ok = ~_at_pole(m, ea[:, 1:3])
        assert ok.mean() > 0.98
        np.testing.assert_allclose(sa[ok], sb[ok], atol=1e-9)


def test_renderer_frame_is_the_smooth_one_on_both_sides_of_an_edge():
    """The geometry pass's frame (stimuli.render.geometry.smooth_frame) is continuous where
    Mitsuba's own (s = dp/du of each triangle) jumps: hits just either side of shared bunny
    edges."""
    pytest.importorskip("mitsuba")
    from stimuli.variant import mitsuba
    from stimuli.render.geometry import smooth_frame
    try:
        mi, dr = mitsuba()
    except RuntimeError as e:
        pytest.skip(str(e))
    m = o.bunny()
    src = m.info["source_vertex"]
    ea, eb = _shared_edges(m, src)
    ea, eb = ea[::7], eb[::7]
    scene = mi.load_dict({"type": "scene", "obj": o.to_mitsuba(m)})
    shape = scene.shapes()[0]
    p = m.positions

    def hits(faces, va, vb):
        mid = 0.5 * (p[va] + p[vb])
        cen = p[m.faces[faces]].mean(1)
        q = mid + 1e-3 * (cen - mid)                    # just inside the face
        n = o.face_frames(m.positions, m.uvs, m.faces)[2][faces]
        n = n / np.linalg.norm(n, axis=1, keepdims=True)
        org = q + 1e-2 * n
        ray = mi.Ray3f(mi.Point3f(*org.T.astype(np.float32)), mi.Vector3f(*(-n).T.astype(np.float32)))
        si = scene.ray_intersect(ray)
        raw_s = np.array(si.sh_frame.s).T
        si = smooth_frame(mi, dr, shape, si)
        return np.array(si.prim_index), raw_s, np.array(si.sh_frame.s).T, np.array(si.sh_frame.n).T

    fa, raw_a, sa, na = hits(ea[:, 0], ea[:, 1], ea[:, 2])
    fb, raw_b, sb, nb = hits(eb[:, 0], eb[:, 1], eb[:, 2])
    ok = (fa == ea[:, 0]) & (fb == eb[:, 0]) & ~_at_pole(m, ea[:, 1:3])
    assert ok.mean() > 0.8
    angle = lambda a, b: np.degrees(np.arccos(np.clip(np.sum(a * b, 1), -1, 1)))   # noqa: E731
    assert np.percentile(angle(na[ok], nb[ok]), 99) < 1.0
    assert np.percentile(angle(sa[ok], sb[ok]), 99) < 2.0          # smooth
    assert np.percentile(angle(raw_a[ok], raw_b[ok]), 90) > 5.0   # Mitsuba's dp/du jumps


def test_tablecloth_stands_on_the_floor(meshes):
    """Issue 14, item 4: the cloth reaches the floor all round (no floating table) and its
    corners lie on it; without a table height it hangs free as before."""
    m = meshes["tablecloth"]
    floor = m.info["floor_y"]
    assert np.isclose(m.positions[:, 1].min(), floor)
    n = int(round(np.sqrt(m.vertex_count))) - 1
    grid = m.positions.reshape(n + 1, n + 1, 3)
    edge = np.concatenate([grid[0], grid[-1], grid[:, 0], grid[:, -1]])
    assert np.allclose(edge[:, 1], floor)                       # the whole hem is on the floor
    on_floor = np.isclose(m.positions[:, 1], floor)
    assert 0.05 < on_floor.mean() < 0.5
    assert np.all(m.normals[on_floor & ~np.isin(np.arange(m.vertex_count), _border(n))][:, 1] > 0.5)
    free = o.tablecloth(24, seed=3, table_height=None)
    assert "floor_y" not in free.info and free.positions[:, 1].min() > -1.0


def _border(n):
    i = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    return np.unique(np.concatenate([i[0], i[-1], i[:, 0], i[:, -1]]))
