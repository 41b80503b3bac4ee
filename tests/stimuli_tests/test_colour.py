import numpy as np
import pytest

from stimuli import colour

cs = pytest.importorskip("colour")


def _srgb():
    """colour-science's sRGB with the matrix derived from primaries, as ours is (its default
    is the 4-digit IEC matrix, which maps RGB white 1e-4 away from D65)."""
    sp = cs.RGB_COLOURSPACES["sRGB"].copy()
    sp.use_derived_transformation_matrices(True)
    return sp


@pytest.fixture
def rgb_samples():
    rng = np.random.default_rng(3)
    x = rng.random((500, 3))
    edge = np.array([[0, 0, 0], [1, 1, 1], [1e-6, 0, 0], [0.002, 0.003, 0.001], [0.04045] * 3,
                     [2.5, 1.2, 3.0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    return np.concatenate([x, edge])


def test_transfer_function_matches_colour_science(rgb_samples):
    ref = cs.models.eotf_sRGB(np.clip(rgb_samples, 0, 1))
    assert np.allclose(colour.srgb_to_linear(np.clip(rgb_samples, 0, 1)), ref, atol=1e-12)
    ref_inv = cs.models.eotf_inverse_sRGB(np.clip(rgb_samples, 0, 1))
    assert np.allclose(colour.linear_to_srgb(np.clip(rgb_samples, 0, 1)), ref_inv, atol=1e-12)


def test_lab_matches_colour_science(rgb_samples):
    sp = _srgb()
    xyz_ref = cs.RGB_to_XYZ(rgb_samples, sp, apply_cctf_decoding=False)
    assert np.allclose(colour.linear_to_xyz(rgb_samples), xyz_ref, atol=1e-12)
    lab_ref = cs.XYZ_to_Lab(xyz_ref, sp.whitepoint)
    lab = colour.linear_to_lab(rgb_samples)
    assert np.max(np.abs(lab - lab_ref)) < 1e-9  # includes above-white inputs (L* > 100)


def test_round_trips(rgb_samples):
    lab = colour.linear_to_lab(rgb_samples)
    assert np.allclose(colour.lab_to_linear(lab), rgb_samples, atol=1e-9)
    assert np.allclose(colour.srgb_to_linear(colour.linear_to_srgb(rgb_samples)), rgb_samples,
                       atol=1e-12)


def test_black_white_and_above_white():
    lab = colour.linear_to_lab(np.array([[0.0, 0, 0], [1, 1, 1], [2, 2, 2]]))
    assert np.allclose(lab[0], 0, atol=1e-12)
    assert np.allclose(lab[1], [100, 0, 0], atol=1e-9)  # white Lambertian facing the light
    assert lab[2, 0] > 100 and np.allclose(lab[2, 1:], 0, atol=1e-9)  # no clipping at white
    # below the linear-segment knee L* is linear in Y (kappa = 903.3)
    assert np.isclose(colour.y_to_lstar(1e-4), 903.2963 * 1e-4, rtol=1e-6)


def test_lstar_float32_and_uint8():
    rng = np.random.default_rng(0)
    rgb = rng.random((64, 3))
    l64 = colour.linear_to_lstar(rgb)
    l32 = colour.linear_to_lstar(rgb.astype(np.float32), dtype=np.float32)
    assert l32.dtype == np.float32 and np.max(np.abs(l32 - l64)) < 1e-3
    assert np.allclose(l64, colour.linear_to_lab(rgb)[:, 0])
    # uint8 input is decoded in float: 255 is white, never wrapped around
    u = np.array([[255, 255, 255], [0, 0, 0], [128, 128, 128]], dtype=np.uint8)
    lab = colour.srgb_to_lab(u)
    assert np.allclose(lab[0], [100, 0, 0], atol=1e-9) and np.allclose(lab[1], 0, atol=1e-12)
    sp = _srgb()
    ref = cs.XYZ_to_Lab(cs.RGB_to_XYZ(u / 255.0, sp, apply_cctf_decoding=True), sp.whitepoint)
    assert np.allclose(lab, ref, atol=1e-9)


def test_to_uint8_clips_not_wraps():
    out = colour.to_uint8(np.array([-0.2, 0.0, 0.5, 1.0, 1.7, np.nan]))
    assert out.tolist() == [0, 0, 128, 255, 255, 0]


def test_primary_matrix_of_any_primaries():
    """rgb_to_xyz_matrix is colour-science's normalised primary matrix, and takes the XYZ
    "primaries" of an OpenEXR header, whose blue (0, 0) has y = 0 (the old private one
    divided by it)."""
    for name in ("ITU-R BT.2020", "ACES2065-1", "Display P3"):
        sp = cs.RGB_COLOURSPACES[name]
        np.testing.assert_allclose(colour.rgb_to_xyz_matrix(sp.primaries, sp.whitepoint),
                                   cs.normalised_primary_matrix(sp.primaries, sp.whitepoint),
                                   rtol=0, atol=1e-12)
    np.testing.assert_allclose(colour.rgb_to_xyz_matrix(colour.XYZ_PRIMARIES_XY, (1 / 3, 1 / 3)),
                               np.eye(3), atol=1e-15)
    d65 = colour.rgb_to_xyz_matrix(colour.XYZ_PRIMARIES_XY, colour.D65_XY)
    np.testing.assert_allclose(d65, np.diag(colour.WHITE_D65), atol=1e-15)
