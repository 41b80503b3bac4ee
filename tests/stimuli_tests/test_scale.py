"""Real-scale BTFs on tiny data: any direction set (151 directions through every stage),
streaming reads in bounded memory, the float16 L* stack's bound, renders that upload
only the images a scene needs."""
import numpy as np
import pytest

from stimuli.materials import btf as btf_mod
from stimuli.materials.directions import DIRECTION_SETS, direction_set, hemi_dist_matrix, spiral
from stimuli.materials.triangulation import triangulation
from stimuli.reduction import similarity as S
from stimuli.reduction.figures import map_image
from stimuli.reduction.quantize import quantize_btf
from stimuli.reduction.statistics import btf_statistics, btf_statistics_reference
from stimuli.reduction.substitution import check_index


def test_spiral151_is_a_ring_free_hemisphere_set():
    d = direction_set("spiral151")
    assert len(d) == 151 and set(DIRECTION_SETS) >= {"ubo81", "spiral151"}
    assert d.theta[0] == 0 and d.theta[-1] == pytest.approx(75.0)
    assert len(np.unique(np.round(d.theta, 6))) == 151          # no two on one ring
    # equal solid angle per direction: equal steps in cos θ
    assert np.allclose(np.diff(np.cos(np.radians(d.theta))), np.diff(np.cos(np.radians(d.theta)))[0])
    tri = triangulation(d)
    assert tri.dim == 2
    # every direction is a vertex of the triangulation and returns itself exactly
    idx, w = tri.locate(d.vectors)
    assert np.array_equal(idx[np.arange(151), np.argmax(w, axis=1)], np.arange(151))
    assert np.allclose(w.max(axis=1), 1.0)
    # per_ring on a set without rings keeps every direction
    assert len(direction_set("spiral151", per_ring=2)) == 151
    # the recipe option: [materials] directions
    from stimuli.config import MaterialsConfig
    from stimuli.materials.resolve import config_directions
    m = MaterialsConfig(directions="spiral151")
    assert config_directions(m.per_ring, m.directions) == d
    assert config_directions(0) == DIRECTION_SETS["ubo81"]()
    with pytest.raises(KeyError, match="spiral151"):
        direction_set("nope")
    with pytest.raises(ValueError):
        spiral(0)


@pytest.fixture(scope="module")
def btf151(tmp_path_factory):
    """A synthetic recipe traced on all 151 spiral lights and 5 of its views, 4² texels,
    through the cache (saved and loaded memory-mapped, as the build does)."""
    pytest.importorskip("mitsuba")
    from stimuli.materials.synth import synthesize
    lights = spiral(151)
    views = lights.subset([0, 9, 40, 77, 120])
    b = synthesize("corduroy", size=4, lights=lights, views=views, supersample=1, seed=3)
    path = b.save(tmp_path_factory.mktemp("m151") / "corduroy151.btf")
    return btf_mod.load(path)


def test_151_directions_through_every_stage(btf151, tmp_path):
    """Statistics, similarity, substitution indices, maps and a small render on a
    151-direction material; each fast stage against its plain reference."""
    b = btf151
    assert (b.ni, b.nv) == (151, 5) and b.images.shape == (5, 151, 4, 4, 3)
    # statistics: streaming chunks = the reference
    st = btf_statistics(b.images, chunk_images=37)
    ref = btf_statistics_reference(np.asarray(b.images))
    assert np.allclose(list(st.as_row().values()), list(ref.as_row().values()), rtol=1e-9)
    # similarity: the fast kernel (view mask + bound skips) against float64 brute force
    eps = [3.0, 9.0]
    sim = S.similarity_from_btf(b, eta=0.8, eps_max=max(eps))
    brute = S.similarity_bruteforce(S.lstar_stack(b, np.float64))
    done = np.isfinite(sim.A)
    assert np.abs(sim.A[done] - brute[done]).max() < 1e-4
    near = hemi_dist_matrix(b.views) < 0.8
    m_view = np.arange(b.n_images) // b.ni
    skipped = ~done & near[m_view[:, None], m_view[None, :]]
    assert np.all(brute[skipped] >= max(eps))
    # indices: Table 2 on the 151 × 5 images, checked against A
    res = quantize_btf(b, eps, eta=0.8)
    for e, I in zip(eps, res.indices):
        check_index(I, brute, b.ni, b.nv, b.views, e, 0.8)
    assert res.k[0] >= res.k[1] and res.k[0] < b.n_images
    # the substitution map: one cell per (light, view)
    assert map_image(res.indices[1], b.ni, b.nv).shape[:2] == (b.ni, b.nv)
    # a small render: the deferred kernel against the numpy reference, full and reduced
    from stimuli.render.geometry import trace
    from stimuli.render.scene import SceneSpec
    from stimuli.render.shade import shade, shade_reference
    spec = SceneSpec("sphere", "point", None, width=16, height=16, supersample=1)
    g = trace(spec, b.lights, b.views, keep_raw=True)
    assert g.n > 50
    for I in (None, res.indices[1]):
        img, s = shade(g, b, I)
        ref_img, s_ref = shade_reference(g, b, I)
        assert np.abs(s - s_ref).max() < 1e-5 * max(1.0, np.abs(s_ref).max())
