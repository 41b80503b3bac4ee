"""Synthetic BTFs (stimuli.materials.synth): determinism, periodicity, scale, orientation,
shadowing, parallax and the σ3 ordering of the recipes.

Tiny sizes (8-32 texels) and ring subsets of the 81 directions, with ni != nv.
"""
import subprocess
import sys

import numpy as np
import pytest

from stimuli.materials.directions import Directions, ring_subset, ubo81
from stimuli.materials.synth import (PAPER_SET, RECIPES, VALIDATION_SET, Surface, get_recipe, recipe_surface,
                                     synthesize, synthesize_surface)
from stimuli.materials.synth import heightfield as hf

LIGHTS = ring_subset(ubo81(), 2)      # 11 directions
VIEWS = ring_subset(ubo81(), 1)       # 6 directions (ni != nv)


def _white_lambert(n=16):
    return Surface.flat(n, albedo=1.0, specular=0.0)


def test_recipe_names():
    assert set(PAPER_SET) == {"alu", "corduroy", "fabric_dark", "leather_dark", "leather_light",
                              "impalla", "wood_dark", "wool"}
    assert set(VALIDATION_SET) == {"fabric_light", "leather_real", "proposte", "pulli",
                                   "wallpaper", "wood_light"}
    assert set(RECIPES) == set(PAPER_SET) | set(VALIDATION_SET)
    for name, r in RECIPES.items():
        assert r.name == name and r.echoes and type(r).__doc__


def test_unknown_recipe_lists_names():
    with pytest.raises(KeyError, match="corduroy"):
        get_recipe("velvet")
    with pytest.raises(KeyError, match="known recipes"):
        synthesize("velvet", size=4)


def test_import_is_light():
    code = "import sys, stimuli.materials.synth; assert 'mitsuba' not in sys.modules and 'drjit' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("name", sorted(RECIPES))
def test_height_fields_are_periodic(name):
    s = recipe_surface(name, 128, seed=3)
    for a in (s.height, s.albedo[..., 1], s.roughness[..., 0]):
        for axis in (0, 1):
            d = np.abs(np.diff(a, axis=axis))
            wrap = np.abs(np.take(a, 0, axis=axis) - np.take(a, -1, axis=axis))
            # the seam is no rougher than the inside of the tile
            assert wrap.max() <= d.max() + 1e-12
    assert s.relief > 0
    assert np.all(s.albedo >= 0) and np.all(s.albedo <= 1)


def test_noise_is_resolution_independent():
    rng = lambda: np.random.default_rng(5)   # noqa: E731
    a = hf.spectral_noise(64, rng(), kmax=10.0)
    b = hf.spectral_noise(128, rng(), kmax=10.0)
    np.testing.assert_allclose(b[::2, ::2], a, atol=1e-9)
    x, y = hf.grid(8)
    assert x[0, 1] > x[0, 0] and y[1, 0] > y[0, 0]   # x along columns, y along rows


def test_shape_dtype_finite_all_recipes():
    dirs_l, dirs_v = ring_subset(ubo81(), 1), Directions([0.0, 60.0], [0.0, 210.0])
    for name in sorted(RECIPES):
        btf = synthesize(name, size=8, lights=dirs_l, views=dirs_v, supersample=1)
        assert btf.images.shape == (2, 6, 8, 8, 3), name
        assert btf.images.dtype == np.float32
        assert np.all(np.isfinite(btf.images)) and btf.images.min() >= 0, name
        assert btf.images.max() > 0.01, name
        assert btf.provenance["recipe"] == name and btf.provenance["seed"] == 2008
        assert btf.provenance["missed_rays"] == 0, name


def test_defaults_are_81_directions():
    b = synthesize_surface(_white_lambert(), size=2, supersample=1)
    assert b.ni == 81 and b.nv == 81 and b.lights == ubo81()


def test_deterministic_for_a_seed():
    a = synthesize("corduroy", size=8, lights=LIGHTS, views=VIEWS, seed=11)
    b = synthesize("corduroy", size=8, lights=LIGHTS, views=VIEWS, seed=11)
    c = synthesize("corduroy", size=8, lights=LIGHTS, views=VIEWS, seed=12)
    assert a.images.tobytes() == b.images.tobytes()
    assert np.abs(a.images - c.images).mean() > 1e-3


def test_absolute_scale_white_lambertian():
    L = Directions([0.0, 30.0, 60.0, 75.0], [0.0, 45.0, 200.0, 300.0])
    V = Directions([0.0, 45.0, 75.0], [0.0, 120.0, 330.0])
    b = synthesize_surface(_white_lambert(), size=4, lights=L, views=V, supersample=2)
    expect = np.cos(np.radians(L.theta))
    for v in range(len(V)):
        for i in range(len(L)):
            np.testing.assert_allclose(b.images[v, i], expect[i], rtol=1e-5, atol=1e-6)


def test_albedo_map_orientation():
    """Texel column x grows with u (s), row y with v (t)."""
    n = 64
    x, y = hf.grid(n)
    alb = np.stack([x, y, np.full_like(x, 0.5)], -1)       # red ramps along s, green along t
    b = synthesize_surface(Surface.flat(n, albedo=alb), size=8, lights=Directions([0.0], [0.0]),
                           views=Directions([0.0], [0.0]), supersample=2)
    img = b.images[0, 0]
    assert np.all(np.diff(img[..., 0], axis=1) > 0) and np.allclose(np.diff(img[..., 0], axis=0), 0, atol=1e-5)
    assert np.all(np.diff(img[..., 1], axis=0) > 0) and np.allclose(np.diff(img[..., 1], axis=1), 0, atol=1e-5)
    np.testing.assert_allclose(img[0, 0, 0], 0.5 / 8, atol=0.02)


@pytest.mark.parametrize("axis", [0, 1])
def test_facet_orientation(axis):
    """A sawtooth whose long faces lean towards +s (+t) is brighter lit from φ=0 (90)
    than from φ=180 (270)."""
    n = 128
    x, y = hf.grid(n)
    c = (x if axis == 0 else y) * 4
    h = -0.06 * (c - np.floor(c))                 # falls along +s (+t): normals tilt that way
    s = Surface(h, albedo=0.8)
    phi = np.array([0.0, 180.0]) + 90.0 * axis
    L = Directions([30.0, 30.0], phi)
    b = synthesize_surface(s, size=16, lights=L, views=Directions([0.0, 30.0], [0.0, 90.0]), supersample=2)
    # faces tilted by 13.5°: cos 16.5° / cos 43.5° = 1.32 (medians skip the step's shadows)
    towards, away = np.median(b.images[:, 0]), np.median(b.images[:, 1])
    assert towards == pytest.approx(1.32 * away, rel=0.03)


def test_parallax_direction():
    """A tall bright ridge along t at u=0.5 seen from φ=0 (viewer on the +s side)
    appears shifted towards smaller x; from φ=180 towards larger x."""
    n = 128
    x, y = hf.grid(n)
    ridge = np.exp(-((x - 0.5) / 0.03) ** 2)
    s = Surface(0.08 * ridge, albedo=np.where(ridge > 0.5, 0.9, 0.1)[..., None] * np.ones(3))
    V = Directions([0.0, 45.0, 45.0], [0.0, 0.0, 180.0])
    b = synthesize_surface(s, size=32, lights=Directions([0.0], [0.0]), views=V, supersample=2)
    cols = np.arange(32) + 0.5
    prof = b.images[:, 0, :, :, 1].mean(axis=1)          # (views, x)
    w = np.clip(prof - 0.15, 0.0, None)                  # the bright ridge top only
    centre = (w * cols).sum(1) / w.sum(1)
    assert abs(centre[0] - 16.0) < 0.5
    # the ridge top (height ~0.08 + mean offset) shifts by about h tan 45° = 2.5 texels
    assert centre[1] < centre[0] - 1.0
    assert centre[2] > centre[0] + 1.0


def test_tiles_are_seamless():
    """Rolling the tile by half its period rolls the BTF by half its width: the
    periodic neighbours shadow and occlude across the tile border."""
    s = recipe_surface("impalla", 128, seed=1)
    half = 64
    roll = lambda a: np.roll(a, half, axis=1)   # noqa: E731
    s2 = Surface(roll(s.height), roll(s.albedo), roll(s.specular), roll(s.roughness),
                 roll(s.tangent_angle), s.ambient)
    L = Directions([0.0, 75.0, 60.0], [0.0, 0.0, 180.0])
    V = Directions([0.0, 60.0], [0.0, 180.0])
    a = synthesize_surface(s, size=16, lights=L, views=V, supersample=2).images
    b = synthesize_surface(s2, size=16, lights=L, views=V, supersample=2).images
    diff = np.abs(np.roll(a, 8, axis=3) - b)
    assert diff.mean() < 1e-3 * a.mean() + 1e-5
    assert np.quantile(diff, 0.99) < 0.02 * a.mean()


def test_deep_groove_is_shadowed_at_grazing_light():
    n = 128
    x, y = hf.grid(n)
    # grooves 0.12 wide (2 texels) and 0.1 deep, centred at u = 0.125, 0.375, ...
    groove = hf.smoothstep(0.06, 0.065, np.abs(((x * 4) % 1.0) - 0.5) / 4)  # 0 in the groove
    s = Surface(0.1 * groove, albedo=0.8)
    L = Directions([0.0, 75.0, 75.0], [0.0, 0.0, 90.0])
    b = synthesize_surface(s, size=16, lights=L, views=Directions([0.0], [0.0]), supersample=2)
    img = b.images[0, ..., 1]                               # (lights, y, x)
    bottom = img[:, :, [1, 2, 5, 6, 9, 10, 13, 14]]         # texels at the groove bottoms
    top = img[:, :, [3, 7, 11, 15]]
    assert bottom[0].mean() > 0.7                           # lit along the normal
    assert bottom[1].mean() < 0.02                          # across the groove: in shadow
    assert bottom[2].mean() > 0.15                          # along the groove: lit
    assert top[1].mean() > 0.15


def test_sigma3_ordering():
    """Rough structured samples vary more in space than smooth ones (Table 1)."""
    from stimuli.reduction.statistics import btf_statistics
    sd3 = {}
    for name in ("impalla", "corduroy", "leather_dark", "wood_dark"):
        b = synthesize(name, size=16, lights=LIGHTS, views=LIGHTS)
        sd3[name] = btf_statistics(b.images).sd()["sigma3"]
    assert min(sd3["impalla"], sd3["corduroy"]) > 1.5 * max(sd3["leather_dark"], sd3["wood_dark"]), sd3
    assert all(1.0 < v < 30.0 for v in sd3.values()), sd3


def test_fills_a_preallocated_memmap(tmp_path):
    L, V = ring_subset(ubo81(), 1), Directions([0.0, 45.0], [0.0, 90.0])
    out = np.lib.format.open_memmap(tmp_path / "img.npy", mode="w+", dtype=np.float32,
                                    shape=(2, 6, 8, 8, 3))
    b = synthesize("wool", size=8, lights=L, views=V, supersample=1, out=out)
    assert b.images is out
    ref = synthesize("wool", size=8, lights=L, views=V, supersample=1)
    assert np.array_equal(np.asarray(out), ref.images)
    with pytest.raises(ValueError, match="shape"):
        synthesize("wool", size=4, lights=L, views=V, supersample=1, out=out)


def test_bad_variant_gives_a_remedy():
    code = ("import numpy as np\n"
            "from stimuli.materials.synth import synthesize_surface, Surface\n"
            "synthesize_surface(Surface.flat(8), size=2)\n")
    env = dict(__import__("os").environ, STIMULI_VARIANT="llvm_no_such_variant")
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert r.returncode != 0
    assert "libllvm19" in r.stderr and "llvm_no_such_variant" in r.stderr
