"""Readers for measured BTF layouts (UBO2003, UTIA) and the read_btf dispatch.

Every test builds its database in tmp_path, in the exact layout, with ni != nv
direction subsets and non-square 8x6 images, so a swapped axis cannot pass.
Each image encodes its own (i, v) in its colour and its row and column in a
ramp, so index order and orientation are both checked.
"""
import io
import shutil
import struct
import zipfile
import zlib

import numpy as np
import pytest
from PIL import Image

from stimuli.materials.btf import BTF, BTFError
from stimuli.colour import linear_to_srgb, srgb_to_linear
from stimuli.materials.directions import ring_subset, ubo81
from stimuli.materials.readers import detect_layout, fmt_angles, read_btf, read_ubo2003, read_utia

H, W = 6, 8
LIGHTS = ring_subset(ubo81(), 2)   # 11 lights
VIEWS = ring_subset(ubo81(), 1)    # 6 views


def pattern(i, v, bits=8):
    """uint8/uint16 image unique to (i, v): R codes i, G codes v, B a ramp in x and y."""
    y, x = np.mgrid[:H, :W]
    a = np.empty((H, W, 3), np.int64)
    a[..., 0] = 20 + 20 * i
    a[..., 1] = 20 + 35 * v
    a[..., 2] = 10 + 20 * x + 8 * y
    if bits == 16:
        return (a * 257 + 3 * x[..., None]).astype(np.uint16)  # low byte varies too
    return a.astype(np.uint8)


def deg(x):
    return int(round(float(x)))


def ubo_name(n, i, v, lights=LIGHTS, views=VIEWS, pole_phi=0):
    tl, pl = deg(lights.theta[i]), deg(lights.phi[i])
    tv, pv = deg(views.theta[v]), deg(views.phi[v])
    if tl == 0:
        pl = pole_phi
    return f"tv{tv:03d}_pv{pv:03d}/{n:05d} tl{tl:03d} pl{pl:03d} tv{tv:03d} pv{pv:03d}.jpg"


def jpeg_bytes(a):
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, "JPEG", quality=100, subsampling=0)
    return buf.getvalue()


def make_ubo(root, pole_phi=0):
    """A UBO2003 folder for LIGHTS x VIEWS; returns {(i, v): relative name}."""
    names, n = {}, 0
    for v in range(len(VIEWS)):
        for i in range(len(LIGHTS)):
            name = ubo_name(n, i, v, pole_phi=pole_phi)
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            (root / name).write_bytes(jpeg_bytes(pattern(i, v)))
            names[(i, v)] = name
            n += 1
    return names


def zip_folder(folder, zpath, prefix=""):
    with zipfile.ZipFile(zpath, "w", zipfile.ZIP_DEFLATED) as zf:
        for f in sorted(folder.rglob("*")):
            if f.is_file():
                zf.write(f, prefix + f.relative_to(folder).as_posix())
    return zpath


def as_codes(images):
    """Linear float → sRGB code values, for comparing with what was written."""
    return linear_to_srgb(np.asarray(images, dtype=np.float64)) * 255.0


def check_ubo(btf, tol=4.0, dtype=np.float32):
    assert btf.images.shape == (len(VIEWS), len(LIGHTS), H, W, 3)
    assert btf.images.dtype == dtype
    assert btf.lights == LIGHTS and btf.views == VIEWS
    codes = as_codes(btf.images)
    for v in range(len(VIEWS)):
        for i in range(len(LIGHTS)):
            # JPEG at quality 100 is still lossy: a few code values.
            np.testing.assert_allclose(codes[v, i], pattern(i, v), atol=tol,
                                       err_msg=f"image (i={i}, v={v})")


# --- PNG writer, independent of the reader's decoder --------------------------

def _chunk(kind, body):
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def png16_bytes(a):
    """16-bit PNG of an (H, W, C) uint16 array, rows cycling through all five
    filter types so the reader's un-filter is exercised on each."""
    h, w = a.shape[:2]
    ch = 1 if a.ndim == 2 else a.shape[2]
    colour = {1: 0, 3: 2, 4: 6}[ch]
    bpp = 2 * ch
    rows = [np.frombuffer(a[y].astype(">u2").tobytes(), np.uint8).astype(np.int64) for y in range(h)]
    out = b""
    for y, row in enumerate(rows):
        ft = y % 5
        prev = rows[y - 1] if y else np.zeros_like(row)
        f = np.empty_like(row)
        for x in range(row.size):
            left = row[x - bpp] if x >= bpp else 0
            up, ul = prev[x], (prev[x - bpp] if x >= bpp else 0)
            if ft == 0:
                pred = 0
            elif ft == 1:
                pred = left
            elif ft == 2:
                pred = up
            elif ft == 3:
                pred = (left + up) // 2
            else:
                p = left + up - ul
                pa, pb, pc = abs(p - left), abs(p - up), abs(p - ul)
                pred = left if pa <= pb and pa <= pc else (up if pb <= pc else ul)
            f[x] = (row[x] - pred) % 256
        out += bytes([ft]) + f.astype(np.uint8).tobytes()
    return (b"\x89PNG\r\n\x1a\n"
            + _chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 16, colour, 0, 0, 0))
            + _chunk(b"IDAT", zlib.compress(out)) + _chunk(b"IEND", b""))


def utia_name(i, v, ext, folder_style="tv"):
    tl, pl = deg(LIGHTS.theta[i]), deg(LIGHTS.phi[i])
    tv, pv = deg(VIEWS.theta[v]), deg(VIEWS.phi[v])
    folder = f"tv{tv:03d}_pv{pv:03d}" if folder_style == "tv" else f"view{v:02d}"
    return f"{folder}/tl{tl:03d}_pl{pl:03d}_tv{tv:03d}_pv{pv:03d}.{ext}"


def make_utia(root, bits=8, folder_style="tv"):
    for v in range(len(VIEWS)):
        for i in range(len(LIGHTS)):
            f = root / utia_name(i, v, "png", folder_style)
            f.parent.mkdir(parents=True, exist_ok=True)
            a = pattern(i, v, bits)
            if bits == 16:
                f.write_bytes(png16_bytes(a))
            else:
                Image.fromarray(a).save(f)


# --- UBO2003 -------------------------------------------------------------------

def test_ubo_folder_round_trip_and_index_order(tmp_path):
    make_ubo(tmp_path / "mat")
    # Files a real database carries beside the images are ignored.
    (tmp_path / "mat" / "readme.txt").write_text("not an image")
    (tmp_path / "mat" / ".DS_Store").write_bytes(b"\0\1")
    (tmp_path / "mat" / "preview.jpg").write_bytes(jpeg_bytes(pattern(0, 0)))
    btf = read_ubo2003(tmp_path / "mat", LIGHTS, VIEWS)
    check_ubo(btf)
    assert btf.provenance == {"reader": "ubo2003", "path": str(tmp_path / "mat")}
    # A flat colour image decodes to srgb_to_linear of its code value.
    assert btf.images[2, 5, 0, 0, 0] == pytest.approx(srgb_to_linear(pattern(5, 2)[0, 0, 0] / 255),
                                                      abs=4e-3)


def test_ubo_pole_phi_is_free_and_options(tmp_path):
    make_ubo(tmp_path / "mat", pole_phi=123)
    btf = read_ubo2003(tmp_path / "mat", LIGHTS, VIEWS, workers=1, dtype=np.float16)
    assert btf.images.dtype == np.float16
    check_ubo(btf, tol=5.0, dtype=np.float16)


@pytest.mark.parametrize("prefix", ["", "wool/"])
def test_ubo_zip_with_and_without_top_folder(tmp_path, prefix):
    make_ubo(tmp_path / "mat")
    z = zip_folder(tmp_path / "mat", tmp_path / "mat.zip", prefix)
    btf = read_ubo2003(z, LIGHTS, VIEWS)
    check_ubo(btf)
    assert btf.provenance == {"reader": "ubo2003", "path": str(z)}
    direct = read_ubo2003(tmp_path / "mat", LIGHTS, VIEWS)
    np.testing.assert_array_equal(btf.images, direct.images)


def test_ubo_folder_with_one_top_folder(tmp_path):
    make_ubo(tmp_path / "outer" / "wool")
    check_ubo(read_ubo2003(tmp_path / "outer", LIGHTS, VIEWS))


def test_ubo_missing_images_named(tmp_path):
    names = make_ubo(tmp_path / "mat")
    for key in [(1, 2), (7, 0)]:
        (tmp_path / "mat" / names[key]).unlink()
    with pytest.raises(BTFError) as e:
        read_ubo2003(tmp_path / "mat", LIGHTS, VIEWS)
    msg = str(e.value)
    assert str(tmp_path / "mat") in msg and "2 missing images of 66" in msg
    for i, v in [(1, 2), (7, 0)]:
        assert fmt_angles((LIGHTS.theta[i], LIGHTS.phi[i], VIEWS.theta[v], VIEWS.phi[v])) in msg


def test_ubo_many_missing_listed_with_count(tmp_path):
    names = make_ubo(tmp_path / "mat")
    shutil.rmtree((tmp_path / "mat" / names[(0, 3)]).parent)
    with pytest.raises(BTFError, match=r"11 missing images of 66[\s\S]*and 3 more"):
        read_ubo2003(tmp_path / "mat", LIGHTS, VIEWS)


def test_ubo_duplicate_image(tmp_path):
    names = make_ubo(tmp_path / "mat")
    src = tmp_path / "mat" / names[(3, 1)]
    dup = src.with_name("09999" + src.name[5:])
    shutil.copy(src, dup)
    with pytest.raises(BTFError, match="more than one image") as e:
        read_ubo2003(tmp_path / "mat", LIGHTS, VIEWS)
    assert str(src) in str(e.value) and str(dup) in str(e.value)
    # Two pole names with different φ are the same light: also a duplicate.
    dup.unlink()
    pole = tmp_path / "mat" / names[(0, 1)]
    shutil.copy(pole, pole.parent / pole.name.replace("pl000", "pl090").replace("00011", "09998"))
    with pytest.raises(BTFError, match="more than one image"):
        read_ubo2003(tmp_path / "mat", LIGHTS, VIEWS)


@pytest.mark.parametrize("damage", ["garbage", "truncated"])
def test_ubo_corrupt_file(tmp_path, damage):
    names = make_ubo(tmp_path / "mat")
    f = tmp_path / "mat" / names[(4, 5)]
    data = f.read_bytes()
    f.write_bytes(b"this is not a jpeg" * 10 if damage == "garbage" else data[:len(data) // 2])
    with pytest.raises(BTFError, match="cannot decode") as e:
        read_ubo2003(tmp_path / "mat", LIGHTS, VIEWS)
    assert str(f) in str(e.value)
    assert fmt_angles((LIGHTS.theta[4], LIGHTS.phi[4], VIEWS.theta[5], VIEWS.phi[5])) in str(e.value)


def test_ubo_corrupt_file_in_zip(tmp_path):
    names = make_ubo(tmp_path / "mat")
    (tmp_path / "mat" / names[(2, 2)]).write_bytes(b"\xff\xd8garbage")
    z = zip_folder(tmp_path / "mat", tmp_path / "mat.zip")
    with pytest.raises(BTFError, match="cannot decode") as e:
        read_ubo2003(z, LIGHTS, VIEWS)
    assert str(z) in str(e.value) and names[(2, 2)] in str(e.value)


def test_ubo_mismatched_size(tmp_path):
    names = make_ubo(tmp_path / "mat")
    f = tmp_path / "mat" / names[(6, 4)]
    f.write_bytes(jpeg_bytes(np.zeros((H + 1, W, 3), np.uint8)))
    with pytest.raises(BTFError, match=r"8x7 pixels.*is 8x6") as e:
        read_ubo2003(tmp_path / "mat", LIGHTS, VIEWS)
    assert str(f) in str(e.value)


def test_ubo_unparsable_name(tmp_path):
    names = make_ubo(tmp_path / "mat")
    folder = (tmp_path / "mat" / names[(0, 0)]).parent
    bad = folder / "00099 tl0x0 pl000 tv000 pv000.jpg"
    bad.write_bytes(jpeg_bytes(pattern(0, 0)))
    with pytest.raises(BTFError, match="do not parse") as e:
        read_ubo2003(tmp_path / "mat", LIGHTS, VIEWS)
    assert str(bad) in str(e.value)


def test_ubo_image_name_outside_view_folder(tmp_path):
    make_ubo(tmp_path / "mat")
    stray = tmp_path / "mat" / "00099 tl000 pl000 tv000 pv000.jpg"
    stray.write_bytes(jpeg_bytes(pattern(0, 0)))
    with pytest.raises(BTFError, match="per-view folder"):
        read_ubo2003(tmp_path / "mat", LIGHTS, VIEWS)


def test_ubo_file_in_wrong_view_folder(tmp_path):
    names = make_ubo(tmp_path / "mat")
    src = tmp_path / "mat" / names[(2, 3)]
    src.rename((tmp_path / "mat" / names[(2, 1)]).parent / src.name)
    with pytest.raises(BTFError, match="is not its folder's"):
        read_ubo2003(tmp_path / "mat", LIGHTS, VIEWS)


def test_ubo_angle_not_in_direction_set(tmp_path):
    names = make_ubo(tmp_path / "mat")
    folder = (tmp_path / "mat" / names[(0, 0)]).parent
    extra = folder / "00500 tl030 pl030 tv000 pv000.jpg"   # θ=30 ring of LIGHTS has φ 0, 180
    extra.write_bytes(jpeg_bytes(pattern(0, 0)))
    with pytest.raises(BTFError, match="light not in the direction set") as e:
        read_ubo2003(tmp_path / "mat", LIGHTS, VIEWS)
    assert str(extra) in str(e.value) and fmt_angles((30, 30, 0, 0)) in str(e.value)
    check_ubo(read_ubo2003(tmp_path / "mat", LIGHTS, VIEWS, ignore_extra=True))


def test_ubo_default_direction_sets_report_missing(tmp_path):
    make_ubo(tmp_path / "mat")
    # Against the full 81 x 81 sampling, this small database is incomplete.
    with pytest.raises(BTFError, match=f"{81 * 81 - 66} missing images of 6561"):
        read_ubo2003(tmp_path / "mat")


# --- UTIA ------------------------------------------------------------------------

@pytest.mark.parametrize("bits", [8, 16])
@pytest.mark.parametrize("folder_style", ["tv", "free"])
def test_utia_png_exact(tmp_path, bits, folder_style):
    make_utia(tmp_path / "mat", bits, folder_style)
    btf = read_utia(tmp_path / "mat", LIGHTS, VIEWS)
    assert btf.images.shape == (len(VIEWS), len(LIGHTS), H, W, 3)
    assert btf.provenance == {"reader": "utia", "path": str(tmp_path / "mat")}
    for v in range(len(VIEWS)):
        for i in range(len(LIGHTS)):
            want = srgb_to_linear(pattern(i, v, bits) / (2.0 ** bits - 1)).astype(np.float32)
            np.testing.assert_allclose(btf.images[v, i], want, rtol=0, atol=1e-6,
                                       err_msg=f"image (i={i}, v={v})")


def test_utia_png16_grey_and_alpha(tmp_path):
    for v in range(len(VIEWS)):
        for i in range(len(LIGHTS)):
            a = pattern(i, v, 16)
            f = tmp_path / utia_name(i, v, "png")
            f.parent.mkdir(parents=True, exist_ok=True)
            rgba = np.concatenate([a, np.full((H, W, 1), 7, np.uint16)], axis=2)
            f.write_bytes(png16_bytes(a[..., 1] if (i + v) % 2 else rgba))
    btf = read_utia(tmp_path, LIGHTS, VIEWS)
    grey = pattern(1, 0, 16)[..., 1:2].repeat(3, axis=2)
    np.testing.assert_allclose(btf.images[0, 1], srgb_to_linear(grey / 65535.0), atol=1e-6)
    np.testing.assert_allclose(btf.images[0, 0], srgb_to_linear(pattern(0, 0, 16) / 65535.0),
                               atol=1e-6)


def test_utia_exr_linear(tmp_path):
    OpenEXR = pytest.importorskip("OpenEXR")
    want = {}
    for v in range(len(VIEWS)):
        for i in range(len(LIGHTS)):
            a = pattern(i, v).astype(np.float32) / 100.0   # linear, above 1: kept
            f = tmp_path / utia_name(i, v, "exr")
            f.parent.mkdir(parents=True, exist_ok=True)
            header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
            chans = ({"RGB": a} if i % 2 else
                     {"R": a[..., 0].astype(np.float16), "G": a[..., 1].astype(np.float16),
                      "B": a[..., 2].astype(np.float16)})
            with OpenEXR.File(header, chans) as out:
                out.write(str(f))
            want[(i, v)] = a if i % 2 else a.astype(np.float16).astype(np.float32)
    # Told that the channels are linear sRGB (the header says nothing): taken as stored.
    btf = read_utia(tmp_path, LIGHTS, VIEWS, exr_colour="linear_srgb")
    assert btf.images.max() > 1.0
    for (i, v), a in want.items():
        np.testing.assert_array_equal(btf.images[v, i], a)
    assert btf.provenance["exr_colour"] == ["linear_srgb (exr_colour of the config)"]


# --- UTIA EXR colour: CIE XYZ (D65) unless the header or the config says otherwise -----

def write_exr(f, channels, chromaticities=None):
    """An EXR of the named (H, W) channels; ``chromaticities`` = 8 floats or None."""
    OpenEXR = pytest.importorskip("OpenEXR")
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    if chromaticities is not None:
        header["chromaticities"] = tuple(float(c) for c in np.ravel(chromaticities))
    f.parent.mkdir(parents=True, exist_ok=True)
    with OpenEXR.File(header, {k: np.ascontiguousarray(a) for k, a in channels.items()}) as out:
        out.write(str(f))


def stored_values(i, v):
    """(H, W, 3) half-float tristimulus values unique to (i, v), some above 1."""
    return (pattern(i, v).astype(np.float64) / 180.0).astype(np.float16)


def make_utia_exr(root, names="RGB", chromaticities=None, values=stored_values):
    """A UTIA folder of EXRs whose channels ``names`` hold ``values(i, v)``; returns them."""
    stored = {}
    for v in range(len(VIEWS)):
        for i in range(len(LIGHTS)):
            a = values(i, v)
            chans = {"Y": a[..., 1]} if names == "Y" else {n: a[..., k] for k, n in enumerate(names)}
            write_exr(root / utia_name(i, v, "exr"), chans, chromaticities)
            stored[(i, v)] = a.astype(np.float64)
    return stored


def _npm(space):
    """RGB → XYZ of a colour-science colourspace, derived by colour-science itself."""
    colour = pytest.importorskip("colour")
    cs = colour.RGB_COLOURSPACES[space]
    return colour.normalised_primary_matrix(cs.primaries, cs.whitepoint), cs


XYZ_CHROMA = [1, 0, 0, 1, 0, 0, 1 / 3, 1 / 3]          # OpenEXR's statement "this file is XYZ"


@pytest.mark.parametrize("case", ["rgb_silent", "xyz_channels", "y_only", "chroma_xyz",
                                  "chroma_srgb", "chroma_bt2020"])
def test_utia_exr_header_cases(tmp_path, case):
    """Each way an EXR header can say (or not say) what its channels hold, against
    matrices colour-science derives itself.  On the old reader every case but the
    two that were linear sRGB already (Y alone, sRGB chromaticities) read wrong:
    XYZ as RGB, and channels X, Y, Z as a grey of Y."""
    srgb, cs = _npm("sRGB")
    to_srgb = np.linalg.inv(srgb)                       # XYZ → linear sRGB
    y_only = case == "y_only"
    if case in ("rgb_silent", "chroma_xyz", "xyz_channels", "y_only"):
        convert = to_srgb
        chroma = XYZ_CHROMA if case == "chroma_xyz" else None
        names = {"xyz_channels": "XYZ", "y_only": "Y"}.get(case, "RGB")
        how = {"rgb_silent": "xyz (header silent)", "chroma_xyz": "xyz (chromaticities: XYZ primaries)",
               "xyz_channels": "xyz (channels X, Y, Z)", "y_only": "luminance (channel Y alone)"}[case]
    elif case == "chroma_srgb":
        convert, names, how = np.eye(3), "RGB", "linear_srgb (chromaticities: sRGB primaries, D65)"
        chroma = np.concatenate([cs.primaries.ravel(), cs.whitepoint])
    else:
        bt2020, b = _npm("ITU-R BT.2020")
        convert, names, how = to_srgb @ bt2020, "RGB", None
        chroma = np.concatenate([b.primaries.ravel(), b.whitepoint])
    stored = make_utia_exr(tmp_path / "mat", names, chroma)
    btf = read_utia(tmp_path / "mat", LIGHTS, VIEWS)
    for (i, v), a in stored.items():
        want = np.repeat(a[..., 1:2], 3, axis=2) if y_only else a @ convert.T
        np.testing.assert_allclose(btf.images[v, i], want, rtol=1e-5, atol=1e-6,
                                   err_msg=f"{case}: image (i={i}, v={v})")
    if how is not None:
        assert btf.provenance["exr_colour"] == [how]
    else:
        assert btf.provenance["exr_colour"][0].endswith("(chromaticities) -> linear sRGB")


def test_utia_exr_config_override(tmp_path, monkeypatch):
    """``[materials] exr_colour`` says otherwise: R, G, B taken as linear sRGB even where
    the UTIA convention would read XYZ, or as XYZ against the header's sRGB chromaticities;
    channels named X, Y, Z stay XYZ.  The config reaches the reader through resolve_material."""
    from stimuli.config import load_config
    from stimuli.configfile import ConfigError
    from stimuli.materials import resolve

    cfg = tmp_path / "config" / "c.toml"
    cfg.parent.mkdir()
    cfg.write_text('[materials]\nexr_colour = "linear_srgb"\n')
    materials = load_config(cfg).materials
    assert materials.exr_colour == "linear_srgb"
    stored = make_utia_exr(tmp_path / "silent")
    btf = read_btf(tmp_path / "silent", LIGHTS, VIEWS, exr_colour=materials.exr_colour)
    for (i, v), a in stored.items():
        np.testing.assert_array_equal(btf.images[v, i], a.astype(np.float32))
    xyz = make_utia_exr(tmp_path / "xyz", "XYZ")
    to_srgb = np.linalg.inv(_npm("sRGB")[0])
    btf = read_btf(tmp_path / "xyz", LIGHTS, VIEWS, exr_colour="linear_srgb")
    np.testing.assert_allclose(btf.images[2, 3], xyz[(3, 2)] @ to_srgb.T, rtol=1e-5, atol=1e-6)

    srgb_chroma = [0.64, 0.33, 0.30, 0.60, 0.15, 0.06, 0.3127, 0.3290]
    stored = make_utia_exr(tmp_path / "lying", chromaticities=srgb_chroma)
    btf = read_btf(tmp_path / "lying", LIGHTS, VIEWS, exr_colour="xyz")
    np.testing.assert_allclose(btf.images[1, 4], stored[(4, 1)] @ to_srgb.T, rtol=1e-5, atol=1e-6)
    assert btf.provenance["exr_colour"] == ["xyz (exr_colour of the config)"]

    seen = {}
    silent = read_btf(tmp_path / "silent", LIGHTS, VIEWS)
    monkeypatch.setattr(resolve, "read_btf", lambda path, *dirs, **kw: seen.update(kw) or silent)
    assert resolve.resolve_material(str(tmp_path / "silent"), materials, tmp_path / "cache") is silent
    assert seen["exr_colour"] == "linear_srgb" and seen["dtype"] == "auto"
    cfg.write_text('[materials]\nexr_colour = "rgb"\n')
    with pytest.raises(ConfigError, match=r"c\.toml: materials\.exr_colour: expected one of 'auto', 'xyz'"):
        load_config(cfg)


def test_utia_exr_known_white_and_colour_to_lstar(tmp_path):
    """End to end: half-float XYZ (D65) as UTIA stores it (header silent) → read_btf → BTF
    → the project's L*a*b*.  The D65 white of Y = 1 is L* = 100, a* = b* = 0; sRGB red
    (XYZ of the IEC 61966-2-1 primary) is L*a*b* = (53.24, 80.09, 67.20); an 18 % grey
    is L* = 49.50.  Read as RGB, the white came out at L* = 99.84 and the red at 56.2."""
    from stimuli.colour import RGB_TO_XYZ, linear_to_lab, linear_to_lstar

    patches = np.array([RGB_TO_XYZ.sum(axis=1), RGB_TO_XYZ[:, 0], 0.18 * RGB_TO_XYZ.sum(axis=1)])
    want = np.array([[100.0, 0.0, 0.0], [53.24, 80.09, 67.20], [49.50, 0.0, 0.0]])

    def values(i, v):                                    # columns: white, red, grey, ...
        return patches[np.arange(W) % 3][None].repeat(H, axis=0).astype(np.float16)

    make_utia_exr(tmp_path / "mat", values=values)
    btf = read_btf(tmp_path / "mat", LIGHTS, VIEWS)
    lab = linear_to_lab(btf.images[:, :, :, :3])           # (nv, ni, H, 3 patches, 3)
    # Half floats keep 11 bits: about 0.005 L* and 0.05 a*, b* at these values.
    np.testing.assert_allclose(lab[..., 0], np.broadcast_to(want[:, 0], lab.shape[:-1]), atol=0.01)
    np.testing.assert_allclose(lab[..., 1:], np.broadcast_to(want[:, 1:], lab.shape[:-1] + (2,)),
                               atol=0.06)
    np.testing.assert_allclose(linear_to_lstar(btf.images[:, :, :, :3]), lab[..., 0], atol=1e-9)


def test_utia_exr_unreadable_channel_sets(tmp_path):
    """Luminance-chroma files and files with both R, G, B and X, Y, Z are refused, naming
    the file (the old reader took the first as a grey of Y, silently)."""
    a = stored_values(0, 0)
    make_utia_exr(tmp_path / "yc")
    f = tmp_path / "yc" / utia_name(5, 3, "exr")
    write_exr(f, {"Y": a[..., 1], "RY": a[..., 0], "BY": a[..., 2]})
    with pytest.raises(BTFError, match="expected R, G, B, or X, Y, Z, or Y alone") as e:
        read_utia(tmp_path / "yc", LIGHTS, VIEWS)
    assert str(f) in str(e.value)
    write_exr(f, {n: a[..., k % 3] for k, n in enumerate("RGBXYZ")})
    with pytest.raises(BTFError, match="both R, G, B and X, Y, Z"):
        read_utia(tmp_path / "yc", LIGHTS, VIEWS)
    write_exr(f, {"R": a[..., 0], "G": a[..., 1], "B": a[..., 2]}, [0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0])
    with pytest.raises(BTFError, match="do not define a colour space"):
        read_utia(tmp_path / "yc", LIGHTS, VIEWS)


def test_utia_exr_mixed_headers_are_logged(tmp_path, caplog):
    """A material whose EXRs are read in different ways (here one file names its channels
    X, Y, Z, the rest are silent) says so: each way with its count, and a warning."""
    make_utia_exr(tmp_path / "mat")
    a = stored_values(2, 1)
    write_exr(tmp_path / "mat" / utia_name(2, 1, "exr"), {n: a[..., k] for k, n in enumerate("XYZ")})
    with caplog.at_level("INFO", logger="stimuli.materials.readers.utia"):
        btf = read_utia(tmp_path / "mat", LIGHTS, VIEWS)
    assert btf.provenance["exr_colour"] == ["xyz (channels X, Y, Z)", "xyz (header silent)"]
    assert f"{len(LIGHTS) * len(VIEWS) - 1} EXR images read as xyz (header silent)" in caplog.text
    assert any(r.levelname == "WARNING" and "not all read the same way" in r.getMessage()
               for r in caplog.records)


def test_light_probe_exr_stays_linear_unless_its_header_says(tmp_path):
    """The same decoder reads light probes: a silent header is linear sRGB there
    (OpenEXR's default), while channels X, Y, Z are converted as for UTIA."""
    from stimuli.materials.readers.utia import decode_exr

    a = stored_values(1, 2)
    write_exr(tmp_path / "p.exr", {n: a[..., k] for k, n in enumerate("RGB")})
    np.testing.assert_array_equal(decode_exr((tmp_path / "p.exr").read_bytes()), a.astype(np.float32))
    write_exr(tmp_path / "x.exr", {n: a[..., k] for k, n in enumerate("XYZ")})
    np.testing.assert_allclose(decode_exr((tmp_path / "x.exr").read_bytes()),
                               a.astype(np.float64) @ np.linalg.inv(_npm("sRGB")[0]).T,
                               rtol=1e-5, atol=1e-6)


def test_utia_errors(tmp_path):
    make_utia(tmp_path / "mat")
    root = tmp_path / "mat"
    f = root / utia_name(3, 2, "png")
    f.write_bytes(b"\x89PNG\r\n\x1a\ngarbage")
    with pytest.raises(BTFError, match="cannot decode") as e:
        read_utia(root, LIGHTS, VIEWS)
    assert str(f) in str(e.value)
    f.unlink()
    with pytest.raises(BTFError, match="1 missing images") as e:
        read_utia(root, LIGHTS, VIEWS)
    assert fmt_angles((LIGHTS.theta[3], LIGHTS.phi[3], VIEWS.theta[2], VIEWS.phi[2])) in str(e.value)
    (root / utia_name(3, 2, "png")).write_bytes(png16_bytes(pattern(3, 2, 16)[:5]))
    with pytest.raises(BTFError, match="8x5 pixels"):
        read_utia(root, LIGHTS, VIEWS)
    (root / utia_name(3, 2, "png")).unlink()
    (root / utia_name(3, 2, "png").replace("tl", "tlx")).write_bytes(b"")
    with pytest.raises(BTFError, match="do not parse"):
        read_utia(root, LIGHTS, VIEWS)


def test_utia_corrupt_png16(tmp_path):
    make_utia(tmp_path, bits=16)
    f = tmp_path / utia_name(5, 1, "png")
    data = bytearray(f.read_bytes())
    data[40] ^= 0xFF   # inside IDAT: the CRC no longer matches
    f.write_bytes(bytes(data))
    with pytest.raises(BTFError, match="CRC") as e:
        read_utia(tmp_path, LIGHTS, VIEWS)
    assert str(f) in str(e.value)


def test_png_unfilter_compiled_matches_pure_python():
    from stimuli.materials.readers import utia

    rng = np.random.default_rng(3)
    h, stride, bpp = 7, 30, 6
    raw = rng.integers(0, 256, (h, stride + 1)).astype(np.uint8)
    raw[:, 0] = np.arange(h) % 5          # every filter type
    raw = raw.reshape(-1)
    ref, bad = utia._unfilter_py(raw, h, stride, bpp)
    assert bad == -1
    out, bad = utia._unfilter(raw, h, stride, bpp)
    assert bad == -1
    np.testing.assert_array_equal(out, ref)
    raw[(stride + 1) * 2] = 9              # row 2: no such filter
    assert utia._unfilter(raw, h, stride, bpp)[1] == 2


# --- read_btf ----------------------------------------------------------------------

def test_read_btf_dispatch(tmp_path):
    make_ubo(tmp_path / "ubo")
    make_utia(tmp_path / "utia")
    z = zip_folder(tmp_path / "ubo", tmp_path / "ubo.zip", "mat/")
    assert detect_layout(tmp_path / "ubo") == "ubo2003"
    assert detect_layout(z) == "ubo2003"
    assert detect_layout(tmp_path / "utia") == "utia"
    check_ubo(read_btf(tmp_path / "ubo", LIGHTS, VIEWS))
    assert read_btf(z, LIGHTS, VIEWS).provenance["reader"] == "ubo2003"
    utia = read_btf(tmp_path / "utia", LIGHTS, VIEWS)
    assert utia.provenance == {"reader": "utia", "path": str(tmp_path / "utia")}

    # A cache folder loads memory-mapped and keeps its images.
    cache = utia.save(tmp_path / "mat")
    assert cache.name == "mat.btf" and detect_layout(cache) == "btf"
    back = read_btf(cache)
    np.testing.assert_array_equal(back.images, utia.images)
    assert back.lights == LIGHTS and back.views == VIEWS
    # ... and lights=/views= select a subset of its directions.
    few = read_btf(cache, lights=LIGHTS.subset([0, 4, 2]), views=VIEWS.subset([5, 1]))
    np.testing.assert_array_equal(few.images, utia.images[[5, 1]][:, [0, 4, 2]])
    with pytest.raises(BTFError, match="not in the cache"):
        read_btf(cache, lights=ubo81())


def test_read_btf_unrecognised(tmp_path):
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "notes.txt").write_text("hello")
    (tmp_path / "junk" / "photo.jpg").write_bytes(jpeg_bytes(pattern(0, 0)))
    with pytest.raises(BTFError) as e:
        read_btf(tmp_path / "junk")
    msg = str(e.value)
    assert str(tmp_path / "junk") in msg
    assert "UBO2003" in msg and "UTIA" in msg and "meta.json" in msg
    with pytest.raises(BTFError, match="no such file"):
        read_btf(tmp_path / "absent")
    (tmp_path / "plain.bin").write_bytes(b"12345")
    with pytest.raises(BTFError, match="not a zip"):
        read_btf(tmp_path / "plain.bin")
    with zipfile.ZipFile(tmp_path / "empty.zip", "w") as zf:
        zf.writestr("readme.txt", "nothing here")
    with pytest.raises(BTFError, match="unrecognised"):
        read_btf(tmp_path / "empty.zip")


def test_result_is_a_btf(tmp_path):
    make_utia(tmp_path)
    btf = read_btf(tmp_path, LIGHTS, VIEWS)
    assert isinstance(btf, BTF) and btf.ni == 11 and btf.nv == 6 and btf.shape_xy == (H, W)
    assert btf.image(4, 3) is not None
    np.testing.assert_array_equal(btf.image(4, 3), btf.flat_images()[3 * btf.ni + 4])


# --- streaming into the cache -------------------------------------------------------

def test_ubo_streams_into_the_cache_as_float16(tmp_path):
    """dtype="auto" with cache=: 8-bit JPEGs are stored as float16, the cache is returned
    memory-mapped with its hash verified, and it equals the in-memory read."""
    from stimuli.materials import btf as btf_mod
    make_ubo(tmp_path / "mat")
    mem = read_ubo2003(tmp_path / "mat", LIGHTS, VIEWS)
    got = read_btf(tmp_path / "mat", LIGHTS, VIEWS, dtype="auto", cache=tmp_path / "c" / "mat.btf")
    assert isinstance(got.images, np.memmap) and got.images.dtype == np.float16
    assert got.provenance["reader"] == "ubo2003" and "content_hash" in got.provenance
    np.testing.assert_array_equal(got.images, mem.images.astype(np.float16))
    # 8-bit values keep to within 2⁻¹¹ ≈ 4.9e-4 relative in float16
    assert np.allclose(got.images, mem.images, rtol=2.0 ** -11, atol=0)
    assert btf_mod.load(tmp_path / "c" / "mat.btf").content_hash() == got.content_hash()
    assert sorted(p.name for p in (tmp_path / "c").iterdir()) == ["mat.btf"]


@pytest.mark.parametrize("bits, want", [(8, np.float16), (16, np.float32)])
def test_utia_auto_dtype_by_bit_depth(tmp_path, bits, want):
    make_utia(tmp_path / "mat", bits, "tv")
    got = read_utia(tmp_path / "mat", LIGHTS, VIEWS, dtype="auto", cache=tmp_path / "mat.btf")
    assert got.images.dtype == want
    mem = read_utia(tmp_path / "mat", LIGHTS, VIEWS)
    np.testing.assert_array_equal(got.images, mem.images.astype(want))


def test_failed_streaming_read_leaves_no_cache(tmp_path):
    names = make_ubo(tmp_path / "mat")
    (tmp_path / "mat" / names[(3, 2)]).write_bytes(b"\xff\xd8 not a jpeg")
    with pytest.raises(BTFError, match="cannot decode"):
        read_ubo2003(tmp_path / "mat", LIGHTS, VIEWS, cache=tmp_path / "c" / "mat.btf")
    assert list((tmp_path / "c").iterdir()) == []          # no cache, no temporary folder


def test_streaming_read_peak_allocation_is_a_few_images(tmp_path):
    """Decoding 66 images into the cache allocates a few images per thread at most
    (tracemalloc sees NumPy's buffers; the memory map is file-backed), where the
    in-memory read holds all of them."""
    import tracemalloc
    h, w = 128, 192
    lights, views = LIGHTS, VIEWS
    for v in range(len(views)):
        for i in range(len(lights)):
            f = tmp_path / "mat" / ubo_name(v * len(lights) + i, i, v)
            f.parent.mkdir(parents=True, exist_ok=True)
            a = np.random.default_rng(v * 100 + i).integers(0, 255, (h, w, 3), dtype=np.uint8)
            f.write_bytes(jpeg_bytes(a))
    image = h * w * 3 * 4                                  # one decoded float32 image
    read_ubo2003(tmp_path / "mat", lights, views, workers=2, cache=tmp_path / "warm.btf")  # imports, LUTs
    peaks = {}
    for what, kw in (("cache", {"cache": tmp_path / "mat.btf", "dtype": "auto"}), ("memory", {})):
        tracemalloc.start()
        btf = read_ubo2003(tmp_path / "mat", lights, views, workers=2, **kw)
        peaks[what] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        del btf
    n = len(lights) * len(views)
    assert peaks["memory"] > n * image                     # the whole BTF, float32
    # a few images per decoding thread (its file's bytes, the 8-bit and the float array),
    # and the main thread's first image: measured 7.7 images for 2 threads
    assert peaks["cache"] < 3 * (2 + 1) * image, peaks


# --- UBO2014 (.btf container) ---------------------------------------------------------

def write_dfmf(path, lights, views, W, H, U, SxV, model=0, version=4, rotations=True, tail=b""):
    """A DFMF08FC file laid out field by field as the public UBO2014 reader reads it:
    U[ch] (nv*ni, nc) and SxV[ch] (W*H, nc) as float16."""
    ext = b""
    if version > 1:
        ext += struct.pack("<I", 0)                                  # cosine flag
    if version > 2:
        xml = b"<material name='test'/>"
        ext += struct.pack("<I", len(xml)) + xml
    if version > 3:
        ext += struct.pack("<I", 3) + b"".join(struct.pack("<I", 1) + n for n in (b"R", b"G", b"B"))
    common = struct.pack("<II80s80s80sf3f", 264 + len(ext), version, b"setup", b"sensor", b"leds",
                         10.0, 1.0, 1.0, 1.0)
    out = [b"!DFMF08FC" + (b"R" if rotations else b""), common, ext, struct.pack("<I", len(views))]
    la = b"".join(struct.pack("<2f", np.radians(t), np.radians(p)) for t, p in zip(lights.theta, lights.phi))
    for t, p in zip(views.theta, views.phi):
        out += [struct.pack("<2f", np.radians(t), np.radians(p)), struct.pack("<I", len(lights)), la]
    out.append(struct.pack("<II", W, H))
    if rotations:
        out.append(struct.pack("<I", 1) + np.eye(3, dtype="<f4").tobytes())
    out.append(struct.pack("<Ii", U[0].shape[1], model) + np.zeros(12, "<f4").tobytes())
    for u, s in zip(U, SxV):
        nc = u.shape[1]
        out += [bytes([2]), struct.pack("<III", nc, u.shape[0], s.shape[0]), np.ones(nc, "<f2").tobytes(),
                u.astype("<f2").tobytes(), s.astype("<f2").tobytes()]
    path.write_bytes(b"".join(out) + tail)


def _dfmf_factors(ni, nv, W, H, nc=5, seed=0):
    rng = np.random.default_rng(seed)
    U = [rng.uniform(0, 0.5, (nv * ni, nc)) for _ in range(3)]
    SxV = [rng.uniform(0, 0.5, (W * H, nc)) for _ in range(3)]
    return U, SxV


def test_ubo2014_container_values_directions_and_orientation(tmp_path):
    from stimuli.materials.readers import ubo2014
    lights = views = ring_subset(ubo81(), 2)   # the format has ni = nv
    ni, nv, W, H = len(lights), len(views), 5, 4
    U, SxV = _dfmf_factors(ni, nv, W, H)
    f = tmp_path / "mat_W5xH4_L11xV11.btf"
    write_dfmf(f, lights, views, W, H, U, SxV)
    assert detect_layout(f) == "ubo2014"
    btf = read_btf(f)
    assert btf.images.shape == (nv, ni, H, W, 3) and btf.lights == lights and btf.views == views
    assert btf.provenance == {"reader": "ubo2014", "path": str(f)}
    head = ubo2014.read_header(f)
    rng = np.random.default_rng(1)
    for _ in range(20):
        i, v, x, y = rng.integers(ni), rng.integers(nv), rng.integers(W), rng.integers(H)
        ref = ubo2014.fetch_reference(f, head, i, v, x, y)
        np.testing.assert_allclose(btf.images[v, i, y, x], ref, rtol=1e-5)
        # the definition by hand, float64: Σ_c U·SxV of column (H-1-y)·W + x
        m, col = v * ni + i, (H - 1 - y) * W + x
        by_hand = [np.dot(U[c][m].astype(np.float16).astype(float), SxV[c][col].astype(np.float16).astype(float))
                   for c in range(3)]
        np.testing.assert_allclose(btf.images[v, i, y, x], by_hand, rtol=1e-5)
    # the older header without XML or channel names, no rotations: the same images
    g = tmp_path / "v1.btf"
    write_dfmf(g, lights, views, W, H, U, SxV, version=1, rotations=False)
    np.testing.assert_array_equal(read_btf(g).images, btf.images)


def test_ubo2014_log_yuv_colour_model_and_streaming(tmp_path):
    from stimuli.materials.readers import ubo2014
    lights = views = ring_subset(ubo81(), 1)
    ni, W, H = len(lights), 3, 2
    U, SxV = _dfmf_factors(ni, ni, W, H, nc=3, seed=2)
    f = tmp_path / "m.btf"
    write_dfmf(f, lights, views, W, H, U, SxV, model=11)
    btf = ubo2014.read_ubo2014(f)
    c = [float(np.dot(U[k][7].astype(np.float16).astype(float), SxV[k][(H - 1) * W].astype(np.float16).astype(float)))
         for k in range(3)]
    y = np.exp(c[0]) - 1e-5
    yuv = np.array([y, c[1] * y + 1e-5, c[2] * y + 1e-5])
    want = np.clip(np.array([[1, 0, 1.13983], [1, -0.39465, -0.5806], [1, 2.03211, 0]]) @ yuv, 0, 1)
    v, i = divmod(7, ni)
    np.testing.assert_allclose(btf.images[v, i, 0, 0], want, rtol=1e-5, atol=1e-7)
    cached = read_btf(f, dtype="auto", cache=tmp_path / "c" / "m.btf")
    assert isinstance(cached.images, np.memmap) and cached.images.dtype == np.float16
    np.testing.assert_array_equal(cached.images, btf.images.astype(np.float16))
    head = ubo2014.read_header(f)
    np.testing.assert_allclose(btf.images[2, 3, 1, 2], ubo2014.fetch_reference(f, head, 3, 2, 2, 1), rtol=1e-5)


def test_ubo2014_bad_files_are_named(tmp_path):
    lights = views = ring_subset(ubo81(), 1)
    U, SxV = _dfmf_factors(len(lights), len(views), 3, 2)
    f = tmp_path / "m.btf"
    write_dfmf(f, lights, views, 3, 2, U, SxV)
    good = f.read_bytes()
    f.write_bytes(good[:-10])
    with pytest.raises(BTFError, match=r"m\.btf: truncated at byte \d+: channel 2's SxV"):
        read_btf(f)
    f.write_bytes(good + b"xx")
    with pytest.raises(BTFError, match="2 bytes after the last channel"):
        read_btf(f)
    f.write_bytes(b"!FMF0" + good[5:])
    with pytest.raises(BTFError, match="an FMF container"):
        read_btf(f)
    write_dfmf(f, lights, views, 3, 2, U, SxV, model=-1)       # an int32, as Bonn's btflib writes it
    with pytest.raises(BTFError, match=r"colour model -1; the reader knows 0"):
        read_btf(f)
    f.write_bytes(good)
    with pytest.raises(BTFError, match="carries its own 6 light directions"):
        read_btf(f, ubo81(), ubo81())
    assert not list(tmp_path.glob(".*tmp*"))
