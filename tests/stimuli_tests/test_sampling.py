"""stimuli.compression.sampling: where the preserved (i, v) pairs lie (Section 9.2, Figure 15)."""
import numpy as np
import pytest

from stimuli.materials.directions import ring_subset, ubo81
from stimuli.compression.sampling import (plot_sampling, preserved_grid, sampling_summary, specular_angle,
                                          summary_csv)

LIGHTS = ring_subset(ubo81(), 4)     # 21 directions
VIEWS = ring_subset(ubo81(), 3)      # 16: ni != nv, so a transpose shows
NI, NV = len(LIGHTS), len(VIEWS)


def _index_from_grid(keep):
    """A valid flat index (m = v*ni + i) preserving exactly keep[i, v]; others point to a kept one."""
    flat = keep.T.reshape(-1)
    I = np.full(flat.size, -1, np.int32)
    src = int(np.flatnonzero(flat)[0])
    I[~flat] = src
    return I


def test_specular_angle_is_zero_at_the_mirror_and_shape():
    ang = specular_angle(LIGHTS, VIEWS)
    assert ang.shape == (NI, NV)
    # the pole light mirrors onto the pole view
    assert ang[0, 0] == pytest.approx(0.0, abs=1e-6)
    # light (θ, φ) and view (θ, φ+180) are mirror images: angle 0; the same direction is 2θ away
    dirs = ubo81()
    full = specular_angle(dirs, dirs)
    assert full[dirs.index_of(45, 20), dirs.index_of(45, 200)] == pytest.approx(0.0, abs=1e-5)
    k = dirs.index_of(30, 0)
    assert full[k, k] == pytest.approx(60.0, abs=1e-6)


def test_preserved_grid_is_rows_illumination():
    I = np.zeros(NI * NV, np.int32)
    I[3 * NI + 5] = -1          # m = v*ni + i with v = 3, i = 5
    g = preserved_grid(I, NI, NV)
    assert g.shape == (NI, NV) and g[5, 3] and g.sum() == 1
    with pytest.raises(ValueError):
        preserved_grid(I[:-1], NI, NV)


def test_preserving_only_near_specular_pairs_is_specular():
    near = specular_angle(LIGHTS, VIEWS) < 30.0
    s = sampling_summary(_index_from_grid(near), LIGHTS, VIEWS)
    assert s["k"] == near.sum() and s["frac_near_preserved"] == 1.0
    assert s["frac_near_uniform"] == pytest.approx(near.sum() / (NI * NV))
    assert s["enrichment"] == pytest.approx(1 / s["frac_near_uniform"])
    assert s["p_value"] < 1e-6 and s["label"] == "specular"
    assert s["mean_angle_preserved"] < s["mean_angle_all"]


def test_far_from_specular_and_random_choices_are_uniform():
    far = specular_angle(LIGHTS, VIEWS) >= 30.0
    s = sampling_summary(_index_from_grid(far), LIGHTS, VIEWS)
    assert s["near_preserved"] == 0 and s["enrichment"] == 0.0 and s["label"] == "uniform"
    rng = np.random.default_rng(0)
    rand = rng.random((NI, NV)) < 0.4
    s = sampling_summary(_index_from_grid(rand), LIGHTS, VIEWS)
    assert 0.6 < s["enrichment"] < 1.6 and s["label"] == "uniform"


def test_ring_densities_add_up_and_follow_the_axes():
    rng = np.random.default_rng(1)
    keep = rng.random((NI, NV)) < 0.3
    s = sampling_summary(_index_from_grid(keep), LIGHTS, VIEWS)
    for axis in ("view", "light"):
        rings = s["rings"][axis]
        assert sum(r["k_pairs"] for r in rings) == s["k"]
        assert sum(r["n_pairs"] for r in rings) == NI * NV
    # everything preserved: every ring at the overall density
    full = sampling_summary(np.full(NI * NV, -1), LIGHTS, VIEWS)
    assert all(r["relative"] == pytest.approx(1.0) for a in ("view", "light") for r in full["rings"][a])
    # only the pole light preserved: its light ring holds every preserved pair, its view rings spread
    keep = np.zeros((NI, NV), bool)
    keep[0, :] = True
    s = sampling_summary(_index_from_grid(keep), LIGHTS, VIEWS)
    light = {r["theta"]: r for r in s["rings"]["light"]}
    assert light[0.0]["density"] == 1.0 and all(light[t]["k_pairs"] == 0 for t in light if t > 0)
    assert all(r["density"] == pytest.approx(1 / NI) for r in s["rings"]["view"])


def test_csv_and_figures(tmp_path):
    rng = np.random.default_rng(2)
    idx = {m: _index_from_grid(rng.random((NI, NV)) < 0.3) for m in ("a", "b", "c")}
    sums = {m: sampling_summary(I, LIGHTS, VIEWS) for m, I in idx.items()}
    eps = {"a": 3.0, "b": 4.5, "c": 6.0}
    a, b = summary_csv(sums, eps)
    assert a.splitlines()[0].startswith("material,eps,k") and len(a.splitlines()) == 4
    assert len(b.splitlines()) == 1 + 3 * (len(sums["a"]["rings"]["view"]) + len(sums["a"]["rings"]["light"]))
    p1, p2 = plot_sampling(idx, sums, eps, NI, NV, tmp_path / "maps.png", tmp_path / "summary.png")
    assert p1.read_bytes()[:4] == b"\x89PNG" and p2.stat().st_size > 1000
