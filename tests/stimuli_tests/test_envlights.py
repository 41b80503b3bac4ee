"""stimuli.scenes.lights: median cut to N directional lights, power, irradiance, Mitsuba."""
import math
from pathlib import Path

import numpy as np
import pytest

from fixtures.probes import write_probe
from stimuli.scenes import envmap as E
from stimuli.scenes import lights as L

#: The measured probes beside the project, when a checkout has them (a bare clone does not).
ASSETS = Path(__file__).resolve().parents[2].parent / "shared" / "assets"
NS = (16, 36, 144, 576)


def maps():
    rng = np.random.default_rng(11)
    black_half = E.sky_grass(16)
    black_half[8:] = 0.0                                  # zero energy: middle cuts, fallbacks
    return {
        "interior": E.interior_windows(32),
        "sky": E.sky_grass(32),
        "random": rng.lognormal(0.0, 2.0, (16, 32, 3)).astype(np.float32),
        "constant": np.ones((12, 24, 3), np.float32),       # exact ties everywhere
        "black_half": black_half,
    }


@pytest.fixture(scope="module")
def probe(tmp_path_factory):
    """A measured-looking HDR probe (:mod:`fixtures.probes`), written to a file and read back."""
    return E.read_envmap(write_probe(tmp_path_factory.mktemp("probe") / "probe.hdr"))


def env_named(name, request):
    if name == "probe":
        return request.getfixturevalue("probe")
    return E.PROCEDURAL["interior_windows" if name == "interior" else "sky_grass"](64)


def rel_rms(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b ** 2)))


@pytest.mark.parametrize("name", ["interior", "sky", "probe"])
def test_power_is_conserved(name, request):
    check_power_is_conserved(env_named(name, request))


def check_power_is_conserved(env):
    total = E.total_power(env)
    for n in NS:
        lights = L.median_cut(env, n)
        assert len(lights) == n
        np.testing.assert_allclose(lights.power.sum(axis=0), total, rtol=1e-6)
        assert (lights.power >= 0).all()
        np.testing.assert_allclose(np.linalg.norm(lights.directions, axis=1), 1.0, rtol=1e-12)


def test_fast_equals_reference():
    for name, env in maps().items():
        for n in (1, 2, 7, 16, 37, 144):
            fast, ref = L.median_cut(env, n), L.median_cut_reference(env, n)
            np.testing.assert_array_equal(fast.regions, ref.regions, err_msg=f"{name} n={n}")
            np.testing.assert_array_equal(fast.energy, ref.energy, err_msg=f"{name} n={n}")
            np.testing.assert_allclose(fast.power, ref.power, rtol=1e-12, atol=1e-300)
            np.testing.assert_allclose(fast.directions, ref.directions, rtol=0, atol=1e-12)


def test_regions_partition_the_map():
    env = E.interior_windows(32)
    for n in (5, 144):
        lights = L.median_cut(env, n)
        cover = np.zeros(env.shape[:2], int)
        for y0, y1, x0, x1 in lights.regions:
            assert y1 > y0 and x1 > x0
            cover[y0:y1, x0:x1] += 1
        assert (cover == 1).all()
        assert np.all(np.diff(lights.energy) <= 0)           # brightest first


def test_equal_energy_cuts():
    """Median cut gives every light about the same energy on a smooth map."""
    env = E.sky_grass(64, sun_to_sky=0.0)                     # no sun: nothing indivisible
    lights = L.median_cut(env, 64)
    e = lights.energy / lights.energy.mean()
    assert e.max() < 1.3 and e.min() > 0.7            # pixel granularity: 64 rows, 64 lights


def test_single_bright_pixel_gives_a_light_in_its_direction():
    h = 64
    env = np.full((h, 2 * h, 3), 1e-4, np.float32)
    # θ = 60° is row 21 (21 · 180°/63); column 31 is φ = 31.5 · 360°/128 = 88.6°, near +X.
    env[21, 31] = 5000.0
    want = E.pixel_directions(h)[21, 31]
    np.testing.assert_allclose(want, E.direction(math.radians(60.0), math.radians(88.59375)), atol=1e-12)
    assert want[0] > 0.86 and abs(want[1] - 0.5) < 1e-12 and abs(want[2]) < 0.03
    for n in (1, 16, 144):
        lights = L.median_cut(env, n)
        brightest = lights.directions[np.argmax(lights.power[:, 0])]
        tol = 0.02 if n == 1 else 1e-3                     # one light also carries the background
        assert np.linalg.norm(brightest - want) < tol
    row, col = E.direction_to_pixel(L.median_cut(env, 16).directions[0], h)
    assert abs(row - 21) < 0.01 and abs(col - 31) < 0.01


def test_every_pixel_a_light_is_the_map():
    env = E.interior_windows(8)                               # 8 × 16 = 128 pixels
    lights = L.median_cut(env, env.shape[0] * env.shape[1])
    normals = L.sphere_normals(50)
    np.testing.assert_allclose(L.lights_irradiance(lights, normals), L.map_irradiance(env, normals),
                               rtol=1e-12)


def _irradiance_errors(env):
    normals = L.sphere_normals(200)
    exact = L.map_irradiance(env, normals)
    return [rel_rms(L.lights_irradiance(L.median_cut(env, n), normals), exact) for n in NS]


@pytest.mark.parametrize("name", ["interior", "sky", "probe"])
def test_irradiance_converges_to_the_map(name, request):
    check_irradiance_converges(env_named(name, request))


def check_irradiance_converges(env):
    err = _irradiance_errors(env)
    assert all(a > b for a, b in zip(err, err[1:])), err
    assert err[0] > 10 * err[-1] and err[2] < 0.01, err


def test_real_probe_lights():
    """The measured grace probe, where a checkout has it: power conserved, irradiance
    converging, as on the synthetic one."""
    p = ASSETS / "grace.hdr"
    if not p.exists():
        pytest.skip(f"{p}: the measured probes are not part of the project "
                    "(the 'probe' cases cover a synthetic one)")
    env = E.read_envmap(p)
    check_power_is_conserved(env)
    check_irradiance_converges(env)


def test_irradiance_of_a_constant_map():
    # A white furnace: every normal sees π · L, exactly by the map quadrature.
    env = np.full((16, 32, 3), 2.0, np.float32)
    normals = L.sphere_normals(20)
    # The quadrature of max(0, cos) is only second-order accurate at 16 rows.
    np.testing.assert_allclose(L.map_irradiance(env, normals), 2.0 * math.pi, rtol=2e-2)
    np.testing.assert_allclose(L.lights_irradiance(L.median_cut(env, 144), normals), 2.0 * math.pi,
                               rtol=3e-2)


def test_arguments():
    env = E.interior_windows(4)                               # 32 pixels
    with pytest.raises(ValueError, match="at least one light"):
        L.median_cut(env, 0)
    with pytest.raises(ValueError, match="cannot make 33 lights from a map of 32 pixels"):
        L.median_cut(env, 33)
    with pytest.raises(E.EnvmapError, match="twice as wide"):
        L.median_cut(np.ones((4, 4, 3)), 2)
    assert len(L.median_cut(env, 32)) == 32
    d = L.median_cut(env, 3).mitsuba_emitters()
    assert sorted(d) == ["light000", "light001", "light002"]
    assert d["light000"]["type"] == "directional" and len(d["light000"]["irradiance"]["value"]) == 3


def test_mitsuba_render_converges_to_the_envmap_render():
    """A diffuse sphere under Mitsuba's ``envmap`` versus the same scene under the N
    median-cut ``directional`` emitters: the error shrinks from N = 16 to 144.

    Reference: ``direct`` with 8 emitter samples and no BSDF samples, 4096 spp of a
    stratified (multijitter) sampler on 32 × 32 pixels (noise ≈ 0.06 %).  Upstream issue
    1861 over-brightens only *delta* emitters when emitter_samples > 1, which an envmap
    is not.  Lights: one render per light, summed (linear in the emitters), because one
    scene with 144 emitters picks one at random per sample and stays noisy; a delta light
    makes each render deterministic up to the pixel-area jitter.  The analytic shading
    ρ/π Σ P max(0, n·ω) on the sphere's sub-pixel normals agrees with those renders.
    """
    from stimuli.variant import mitsuba
    mi, dr = mitsuba()
    env = E.interior_windows(32)
    res, albedo = 32, 0.5

    def scene(emitters, spp, integrator):
        return {"type": "scene", "integrator": integrator,
                "sensor": {"type": "orthographic",
                           # ±0.68 of the unit sphere: every sub-pixel ray hits it.
                           "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0.3, 3], target=[0, 0, 0],
                                                                      up=[0, 1, 0])
                           @ mi.ScalarTransform4f().scale([0.68, 0.68, 1]),
                           "film": {"type": "hdrfilm", "width": res, "height": res,
                                    "rfilter": {"type": "box"}, "pixel_format": "rgb"},
                           "sampler": {"type": "multijitter", "sample_count": spp}},
                "sphere": {"type": "sphere",
                           "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [albedo] * 3}}},
                **emitters}

    ref_scene = mi.load_dict(scene({"env": {"type": "envmap", "bitmap": mi.Bitmap(env)}}, 4096,
                                   {"type": "direct", "emitter_samples": 8, "bsdf_samples": 0}))
    ref = np.array(mi.render(ref_scene, seed=1), np.float64)

    one = mi.load_dict(scene({"light": {"type": "directional", "direction": [0, 0, -1],
                                        "irradiance": {"type": "rgb", "value": [1.0, 1.0, 1.0]}}},
                             16, {"type": "direct"}))
    params = mi.traverse(one)

    def per_light_render(lights):
        img = np.zeros((res, res, 3))
        for d, p in zip(lights.directions, lights.power):
            params["light.irradiance.value"] = mi.Color3f([float(c) for c in p])
            up = [0, 1, 0] if abs(d[1]) < 0.9 else [1, 0, 0]
            params["light.to_world"] = mi.Transform4f().look_at(origin=[0, 0, 0],
                                                                target=[float(-c) for c in d], up=up)
            params.update()
            img += np.array(mi.render(one, seed=0), np.float64)
        return img

    # Sub-pixel normals of the same camera, for the analytic shading.
    ss = 4
    g = (np.arange(res * ss) + 0.5) / (res * ss)
    x, y = np.meshgrid(g, g)
    rays, _ = one.sensors()[0].sample_ray(0.0, 0.5, mi.Point2f(x.ravel(), y.ravel()), mi.Point2f(0.5, 0.5))
    si = one.ray_intersect(rays)
    assert bool(dr.all(si.is_valid()))
    normals = np.array(si.sh_frame.n, np.float64).T

    def analytic(irr):
        return (albedo / math.pi * irr).reshape(res, ss, res, ss, 3).mean(axis=(1, 3))

    err = {}
    for n in (16, 144):
        lights = L.median_cut(env, n)
        img = per_light_render(lights)
        err[n] = rel_rms(img, ref)
        assert rel_rms(analytic(L.lights_irradiance(lights, normals)), img) < 2e-3
        if n == 16:                  # mitsuba_emitters() in one scene: same light, sampled
            many = mi.load_dict(scene(lights.mitsuba_emitters(), 256, {"type": "direct"}))
            assert rel_rms(np.array(mi.render(many, seed=2), np.float64), img) < 0.02
    # The map's own quadrature stands for Mitsuba's bilinear map (convention and scale agree).
    err_map = rel_rms(analytic(L.map_irradiance(env, normals)), ref)
    assert err_map < 4e-3, err_map
    print(f"relative RMS vs envmap render: N=16 {err[16]:.4f}, N=144 {err[144]:.4f}, map {err_map:.4f}")
    assert err[16] > 3 * err[144] and err[144] < 0.01, err
