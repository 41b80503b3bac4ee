"""stimuli.scenes.envmap: the lat-long convention, solid angles, RGBE/EXR I/O, procedural maps."""
import math
from pathlib import Path

import numpy as np
import pytest

from fixtures.probes import HEIGHT, synthetic_probe, write_probe
from stimuli.scenes import envmap as E

#: The measured probes beside the project, when a checkout has them (a bare clone does not).
ASSETS = Path(__file__).resolve().parents[2].parent / "shared" / "assets"
REAL_PROBES = ("grace.hdr", "wells.hdr")


@pytest.fixture(scope="module")
def probe_file(tmp_path_factory):
    """The synthetic probe of :mod:`fixtures.probes`, RLE RGBE written by Mitsuba."""
    return write_probe(tmp_path_factory.mktemp("probe") / "probe.hdr")


def random_map(h, seed=0, scale=1.0):
    rng = np.random.default_rng(seed)
    return (scale * rng.lognormal(0.0, 1.5, (h, 2 * h, 3))).astype(np.float32)


# --- convention -----------------------------------------------------------------

def test_mapping_axes():
    h, w = 9, 18
    d = E.pixel_directions(h, w)
    np.testing.assert_allclose(d[0], np.broadcast_to([0, 1, 0], (w, 3)), atol=1e-15)   # zenith +Y
    np.testing.assert_allclose(d[-1], np.broadcast_to([0, -1, 0], (w, 3)), atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0)
    # φ = 0 is −Z, 90° is +X, 180° (the image centre) +Z, 270° −X (on the horizon row).
    for phi, want in ((0.0, [0, 0, -1]), (90.0, [1, 0, 0]), (180.0, [0, 0, 1]), (270.0, [-1, 0, 0])):
        np.testing.assert_allclose(E.direction(math.pi / 2, math.radians(phi)), want, atol=1e-15)
    theta, phi = E.angles(h, w)
    assert theta[0] == 0 and math.isclose(theta[-1], math.pi)
    np.testing.assert_allclose(phi[[0, -1]], [math.pi / w, 2 * math.pi - math.pi / w])


def test_direction_to_pixel_inverts_pixel_directions():
    h = 16
    d = E.pixel_directions(h)
    row, col = E.direction_to_pixel(d[1:-1], h)        # the pole rows have no azimuth
    yy, xx = np.mgrid[1:h - 1, 0:2 * h]
    np.testing.assert_allclose(row, yy, atol=1e-9)
    np.testing.assert_allclose(col, xx, atol=1e-9)


def test_solid_angles_integrate_the_bilinear_map():
    h, w = 12, 24
    wts = E.solid_angles(h, w)
    assert math.isclose(wts.sum(), 4 * math.pi, rel_tol=1e-13)
    theta, _ = E.angles(h, w)
    # Inside the map the weights are ∝ sin θ.
    ratio = wts[1:-1, 0] / np.sin(theta[1:-1])
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-12)
    # A map that varies in θ only: Σ L w equals ∫∫ of its linear interpolant, by fine quadrature.
    rows = np.random.default_rng(3).random(h)
    t = np.linspace(0.0, math.pi, 200001)
    f = np.interp(t, theta, rows) * np.sin(t)
    exact = 2 * math.pi * np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(t))
    env = np.repeat(np.repeat(rows[:, None, None], w, axis=1), 3, axis=2)
    np.testing.assert_allclose(E.total_power(env), exact, rtol=1e-8)


def test_check_envmap():
    with pytest.raises(E.EnvmapError, match="twice as wide"):
        E.check_envmap(np.ones((8, 8, 3)), "ball.hdr")
    with pytest.raises(E.EnvmapError, match="RGB"):
        E.check_envmap(np.ones((8, 16)), "grey.hdr")
    bad = np.ones((8, 16, 3))
    bad[2, 3, 1] = np.nan
    with pytest.raises(E.EnvmapError, match="bad.exr: contains 1 non-finite"):
        E.check_envmap(bad, "bad.exr")
    neg = np.ones((8, 16, 3))
    neg[0, 0, 0] = -1e-3
    with pytest.warns(UserWarning, match="negative values clipped"):
        out = E.check_envmap(neg, "ring.exr")
    assert out.dtype == np.float32 and out.min() == 0.0


# --- RGBE ---------------------------------------------------------------------------

@pytest.mark.parametrize("rle", [True, False])
def test_rgbe_round_trip(tmp_path, rle):
    a = random_map(16, seed=1, scale=3.0)
    a[0, :5] = 0.0                                    # black pixels
    a[3, 4] = [1e4, 2e-3, 0.0]                        # a huge dynamic range inside one pixel
    a[5, 0:20] = [0.25, 0.5, 1.0]                     # a run the encoder compresses
    f = E.write_rgbe(tmp_path / "m.hdr", a, rle=rle)
    b = E.read_rgbe(f)
    assert b.shape == a.shape and b.dtype == np.float32
    # RGBE keeps 8 mantissa bits of the largest channel: error < 2^-7 of it, never above it.
    vmax = a.max(axis=-1, keepdims=True)
    assert np.all(b <= a) and np.all(a - b <= vmax * 2.0 ** -7)
    np.testing.assert_array_equal(b[5, 0:20], np.broadcast_to([0.25, 0.5, 1.0], (20, 3)))
    np.testing.assert_array_equal(b[0, :5], 0.0)
    # Stored values survive a second trip unchanged; run-length and flat files agree.
    np.testing.assert_array_equal(E.decode_rgbe(E.encode_rgbe(b, rle=not rle)), b)
    if rle:                                           # really run-length coded
        assert f.read_bytes().split(b"+X 32\n", 1)[1][:4] == bytes([2, 2, 0, 32])
        flat = np.full((16, 32, 3), 0.5, np.float32)
        assert len(E.encode_rgbe(flat)) < len(E.encode_rgbe(flat, rle=False)) / 5


def _flat_rgbe(q, res_line):
    return b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n" + res_line + b"\n" + q.tobytes()


def test_rgbe_scan_orders():
    img = random_map(4, seed=2)                       # 4 × 8
    q = E._float_to_rgbe(img)
    want = E.decode_rgbe(E.encode_rgbe(img, rle=False))
    h, w = img.shape[:2]
    cases = {
        f"-Y {h} +X {w}": q,
        f"+Y {h} +X {w}": q[::-1],
        f"-Y {h} -X {w}": q[:, ::-1],
        f"+X {w} -Y {h}": q.transpose(1, 0, 2),
        f"-X {w} +Y {h}": q[::-1, ::-1].transpose(1, 0, 2),
    }
    for res, stored in cases.items():
        got = E.decode_rgbe(_flat_rgbe(np.ascontiguousarray(stored), res.encode()), res)
        np.testing.assert_array_equal(got, want, err_msg=res)


def test_rgbe_old_style_runs():
    # Two pixels, then (1, 1, 1, 3): repeat the last pixel 3 times (a 5-pixel line).
    px = bytes([100, 50, 25, 130, 10, 20, 30, 129]) + bytes([1, 1, 1, 3])
    data = b"#?RGBE\n\n-Y 1 +X 5\n" + px
    got = E.decode_rgbe(data)
    assert got.shape == (1, 5, 3)
    np.testing.assert_array_equal(got[0, 2:], np.broadcast_to(got[0, 1], (3, 3)))
    np.testing.assert_allclose(got[0, 0], np.array([100, 50, 25]) * 2.0 ** (130 - 136))


def test_rgbe_errors_name_the_file(tmp_path):
    good = E.encode_rgbe(random_map(16, seed=4))
    f = tmp_path / "cut.hdr"
    f.write_bytes(good[: len(good) * 2 // 3])
    with pytest.raises(E.EnvmapError, match=r"cut\.hdr: truncated"):
        E.read_envmap(f)
    f = tmp_path / "flatcut.hdr"
    f.write_bytes(E.encode_rgbe(random_map(16, seed=4), rle=False)[:-7])
    with pytest.raises(E.EnvmapError, match=r"flatcut\.hdr: truncated"):
        E.read_envmap(f)
    cases = {
        "nosig.hdr": b"RADIANCE\n\n-Y 2 +X 4\n",
        "nores.hdr": b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n",
        "badres.hdr": b"#?RADIANCE\n\n-Y two +X 4\n" + bytes(32),
        "xyze.hdr": b"#?RADIANCE\nFORMAT=32-bit_rle_xyze\n\n-Y 2 +X 4\n" + bytes(32),
        "nohead.hdr": b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n",
    }
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(E.EnvmapError, match=name.replace(".", r"\.")):
            E.read_rgbe(tmp_path / name)
    # A run-length line whose run overflows the width.
    h, w = 2, 8
    line = bytes([2, 2, 0, w]) + bytes([128 + 9, 7]) * 4
    f = tmp_path / "overrun.hdr"
    f.write_bytes(b"#?RADIANCE\n\n-Y 2 +X 8\n" + line * h)
    with pytest.raises(E.EnvmapError, match=r"overrun\.hdr: bad run length in scanline 0"):
        E.read_rgbe(f)
    with pytest.raises(E.EnvmapError, match="missing.hdr: cannot read"):
        E.read_envmap(tmp_path / "missing.hdr")
    (tmp_path / "pic.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    with pytest.raises(E.EnvmapError, match=r"pic\.png: neither Radiance RGBE nor OpenEXR"):
        E.read_envmap(tmp_path / "pic.png")
    with pytest.raises(E.EnvmapError, match="finite, non-negative"):
        E.encode_rgbe(-np.ones((2, 4, 3)))


# --- EXR --------------------------------------------------------------------------------

def test_exr_read(tmp_path):
    OpenEXR = pytest.importorskip("OpenEXR")
    a = random_map(8, seed=5, scale=10.0)

    def header():                                      # File() fills in the data window: one each
        return {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}

    with OpenEXR.File(header(), {"RGB": a}) as out:
        out.write(str(tmp_path / "m.exr"))
    np.testing.assert_array_equal(E.read_envmap(tmp_path / "m.exr"), a)
    half = {c: a[..., i].astype(np.float16) for i, c in enumerate("RGB")}
    with OpenEXR.File(header(), half) as out:
        out.write(str(tmp_path / "h.exr"))
    np.testing.assert_array_equal(E.get_envmap(tmp_path / "h.exr"), a.astype(np.float16).astype(np.float32))
    with OpenEXR.File(header(), {"RGB": np.ascontiguousarray(a[:, :8])}) as out:  # 8 × 8
        out.write(str(tmp_path / "square.exr"))
    with pytest.raises(E.EnvmapError, match=r"square\.exr: a lat-long map is twice as wide"):
        E.read_envmap(tmp_path / "square.exr")
    data = (tmp_path / "m.exr").read_bytes()
    (tmp_path / "broken.exr").write_bytes(data[: len(data) // 2])
    with pytest.raises(E.EnvmapError, match=r"broken\.exr"):
        E.read_envmap(tmp_path / "broken.exr")


# --- procedural maps and the real probes -----------------------------------------------

def test_procedural_maps():
    from stimuli.colour import luminance_y
    for name, make in E.PROCEDURAL.items():
        a = make(32)
        assert a.shape == (32, 64, 3) and a.dtype == np.float32
        assert np.isfinite(a).all() and a.min() > 0, name
        np.testing.assert_array_equal(a, make(32))             # deterministic
        np.testing.assert_array_equal(E.get_envmap(name, 32), a)
    # Interior: a dim room, most of the power from a few bright, coloured windows.
    a = E.interior_windows(64)
    e = luminance_y(a) * E.solid_angles(64)
    bright = luminance_y(a) > 1.0
    assert bright.mean() < 0.05 and e[bright].sum() > 0.6 * e.sum()
    win = a[bright]
    assert (win[:, 2] > 2 * win[:, 0]).any() and (win[:, 0] > 2 * win[:, 2]).any()  # blue and red glass
    assert (win[:, 1] > 1.5 * np.maximum(win[:, 0], win[:, 2])).any()               # green glass
    # Sky over grass: blue sky, green ground, the sun where asked.
    s = E.sky_grass(64, sun_elevation=30.0, sun_azimuth=200.0)
    theta, phi = E.angles(64)
    sky, ground = s[theta < math.pi / 2 - 0.1], s[theta > math.pi / 2 + 0.2]
    assert sky[..., 2].mean() > sky[..., 0].mean()
    assert (ground[..., 1] > ground[..., 0]).all() and (ground[..., 1] > ground[..., 2]).all()
    y, x = np.unravel_index(np.argmax(luminance_y(s)), s.shape[:2])
    assert abs(math.degrees(theta[y]) - 60.0) < 3.0 and abs(math.degrees(phi[x]) - 200.0) < 3.0
    with pytest.raises(E.EnvmapError, match="no such file, and not a procedural map"):
        E.get_envmap("grace")


def test_probe_file(probe_file):
    """A probe file as a third-party tool writes it (run-length RGBE, zeros, 10⁵ of
    dynamic range) reads back as the map that was written, within RGBE's precision."""
    a = E.read_envmap(probe_file)
    assert a.shape == (HEIGHT, 2 * HEIGHT, 3) and a.dtype == np.float32
    assert np.isfinite(a).all() and a.min() == 0 and a.max() > 1000.0
    assert (E.total_power(a) > 0).all()
    want = synthetic_probe()
    # RGBE keeps 8 mantissa bits of a pixel's largest channel.
    assert np.all(np.abs(a - want) <= want.max(axis=-1, keepdims=True) * 2.0 ** -7)
    np.testing.assert_array_equal(a[want.max(axis=-1) == 0], 0.0)


def test_real_probes():
    """The measured probes beside the project, where a checkout has them: readable, HDR,
    and read exactly as Mitsuba reads them."""
    paths = [ASSETS / n for n in REAL_PROBES]
    if not all(p.exists() for p in paths):
        pytest.skip(f"{ASSETS}: the measured probes are not part of the project "
                    "(test_probe_file covers a synthetic one)")
    from stimuli.variant import mitsuba
    mi, _ = mitsuba()
    for p in paths:
        a = E.read_envmap(p)
        assert a.shape == (128, 256, 3) and a.dtype == np.float32, p.name
        assert np.isfinite(a).all() and a.min() >= 0 and a.max() > 1.0, p.name
        assert (E.total_power(a) > 0).all(), p.name
        np.testing.assert_array_equal(np.array(mi.Bitmap(str(p))), a, err_msg=p.name)


def test_mitsuba_sees_the_same_map(tmp_path, probe_file):
    """The convention is Mitsuba's: its envmap returns pixel (y, x) in the direction
    ``pixel_directions`` gives, and its RGBE reader agrees with ours, on a file we wrote
    and on a probe file Mitsuba wrote."""
    from stimuli.variant import mitsuba
    mi, dr = mitsuba()
    env = random_map(8, seed=6)
    em = mi.load_dict({"type": "envmap", "bitmap": mi.Bitmap(env)})
    # The pole rows are one direction each, so only a constant row has a value there.
    d = E.pixel_directions(8)[1:-1].reshape(-1, 3)
    si = dr.zeros(mi.SurfaceInteraction3f, len(d))
    si.wi = mi.Vector3f(*(-d.T))                       # wi points away from the emitter
    got = np.array(em.eval(si)).T.reshape(6, 16, 3)
    np.testing.assert_allclose(got, env[1:-1], rtol=1e-4, atol=1e-5 * env.max())  # float32 lerp
    f = E.write_rgbe(tmp_path / "m.hdr", env)
    np.testing.assert_array_equal(np.array(mi.Bitmap(str(f))), E.read_rgbe(f))
    np.testing.assert_array_equal(np.array(mi.Bitmap(str(probe_file))), E.read_envmap(probe_file))
