"""Colour conversions: sRGB ↔ linear sRGB ↔ CIE XYZ ↔ CIE L*a*b* (D65).

The paper computes every metric on the luminance channel L* of CIE LAB
(Section 4).  BTF values are apparent reflectance, so the reference white is
Y_n = 1 (docs/architecture.md, "Absolute scale"): a white Lambertian facing
the light has L* = 100, and values above white give L* > 100 without clipping.

All functions are vectorised over a trailing axis of length 3, accept any
float or uint8 input, and compute in float64 unless told otherwise, so
float32 inputs near black or above white lose nothing.

References
----------
IEC 61966-2-1:1999 (sRGB transfer function and primaries).
SMPTE RP 177-1993 (deriving the RGB → XYZ matrix from primaries and white).
CIE 15:2004, Colorimetry, 3rd ed. (CIE 1976 L*a*b*).
"""
from __future__ import annotations

import numpy as np

#: CIE xy chromaticities of the sRGB primaries and of the D65 white (IEC 61966-2-1).
SRGB_PRIMARIES_XY = np.array([[0.64, 0.33], [0.30, 0.60], [0.15, 0.06]])
D65_XY = np.array([0.3127, 0.3290])
#: The CIE XYZ "primaries" (X, Y, Z themselves), as an OpenEXR ``chromaticities``
#: attribute states that a file holds XYZ: red (1, 0), green (0, 1), blue (0, 0).
XYZ_PRIMARIES_XY = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])


def rgb_to_xyz_matrix(primaries_xy, white_xy) -> np.ndarray:
    """The normalised primary matrix (SMPTE RP 177): RGB → CIE XYZ, RGB (1, 1, 1) → the white with Y = 1.

    Parameters
    ----------
    primaries_xy : array (3, 2)
        CIE xy of the red, green and blue primaries.  A primary may have y = 0
        (the XYZ primaries: blue = (0, 0)): its column is built from (x, y, 1 − x − y),
        not from (x/y, 1, z/y).
    white_xy : array (2,)
        CIE xy of RGB (1, 1, 1); y > 0.

    Returns
    -------
    ndarray (3, 3)
        ``XYZ = M @ RGB``, float64.
    """
    prim = np.asarray(primaries_xy, np.float64)
    x, y = np.asarray(white_xy, np.float64)
    P = np.stack([prim[:, 0], prim[:, 1], 1.0 - prim[:, 0] - prim[:, 1]])   # columns: primaries
    return P * np.linalg.solve(P, np.array([x / y, 1.0, (1.0 - x - y) / y]))


#: Linear sRGB → XYZ for the D65 white, derived from the primaries in float64.
RGB_TO_XYZ = rgb_to_xyz_matrix(SRGB_PRIMARIES_XY, D65_XY)
XYZ_TO_RGB = np.linalg.inv(RGB_TO_XYZ)
#: D65 white in XYZ with Y_n = 1 (the row sums of RGB_TO_XYZ).
WHITE_D65 = RGB_TO_XYZ.sum(axis=1)

_EPS = 216.0 / 24389.0   # (6/29)^3
_KAPPA = 24389.0 / 27.0  # (29/3)^3


def _as_float(x, dtype=np.float64) -> np.ndarray:
    x = np.asarray(x)
    if x.dtype == np.uint8:
        return x.astype(dtype) / 255.0  # never compute in uint8: it wraps around
    return x.astype(dtype, copy=False)


def srgb_to_linear(c, dtype=np.float64) -> np.ndarray:
    """sRGB-encoded values (float in [0, 1] or uint8) → linear; odd-symmetric below 0."""
    c = _as_float(c, dtype)
    a = np.abs(c)
    lin = np.where(a <= 0.04045, a / 12.92, ((a + 0.055) / 1.055) ** 2.4)
    return np.copysign(lin, c).astype(dtype, copy=False)


def linear_to_srgb(c, dtype=np.float64) -> np.ndarray:
    """Linear → sRGB encoding (no clipping; see :func:`to_uint8`)."""
    c = _as_float(c, dtype)
    a = np.abs(c)
    enc = np.where(a <= 0.0031308, 12.92 * a, 1.055 * a ** (1 / 2.4) - 0.055)
    return np.copysign(enc, c).astype(dtype, copy=False)


def to_uint8(srgb) -> np.ndarray:
    """Quantise sRGB in [0, 1] to uint8, clipping (not wrapping) out-of-range values."""
    s = np.nan_to_num(np.asarray(srgb, dtype=np.float64), nan=0.0)
    return np.clip(np.rint(s * 255.0), 0, 255).astype(np.uint8)


def linear_to_xyz(rgb, dtype=np.float64) -> np.ndarray:
    return _as_float(rgb, dtype) @ RGB_TO_XYZ.T.astype(dtype)


def xyz_to_linear(xyz, dtype=np.float64) -> np.ndarray:
    return _as_float(xyz, dtype) @ XYZ_TO_RGB.T.astype(dtype)


def _f(t):
    return np.where(t > _EPS, np.cbrt(t), (_KAPPA * t + 16.0) / 116.0)


def _f_inv(f):
    f3 = f ** 3
    return np.where(f3 > _EPS, f3, (116.0 * f - 16.0) / _KAPPA)


def xyz_to_lab(xyz, white=WHITE_D65, dtype=np.float64) -> np.ndarray:
    """CIE XYZ → CIE 1976 L*a*b* (CIE 15:2004, eq. 8.1–8.3)."""
    xyz = _as_float(xyz, dtype)
    f = _f(xyz / np.asarray(white, dtype=dtype))
    L = 116.0 * f[..., 1] - 16.0
    a = 500.0 * (f[..., 0] - f[..., 1])
    b = 200.0 * (f[..., 1] - f[..., 2])
    return np.stack([L, a, b], axis=-1).astype(dtype, copy=False)


def lab_to_xyz(lab, white=WHITE_D65, dtype=np.float64) -> np.ndarray:
    lab = _as_float(lab, dtype)
    fy = (lab[..., 0] + 16.0) / 116.0
    fx = fy + lab[..., 1] / 500.0
    fz = fy - lab[..., 2] / 200.0
    return (np.stack([_f_inv(fx), _f_inv(fy), _f_inv(fz)], axis=-1)
            * np.asarray(white, dtype=dtype)).astype(dtype, copy=False)


def linear_to_lab(rgb, dtype=np.float64) -> np.ndarray:
    """Linear sRGB (apparent reflectance) → L*a*b*."""
    return xyz_to_lab(linear_to_xyz(rgb, dtype), dtype=dtype)


def lab_to_linear(lab, dtype=np.float64) -> np.ndarray:
    return xyz_to_linear(lab_to_xyz(lab, dtype=dtype), dtype)


def srgb_to_lab(srgb, dtype=np.float64) -> np.ndarray:
    return linear_to_lab(srgb_to_linear(srgb, dtype), dtype)


def luminance_y(rgb, dtype=np.float64) -> np.ndarray:
    """Relative luminance Y of linear sRGB (the middle row of RGB_TO_XYZ)."""
    return _as_float(rgb, dtype) @ RGB_TO_XYZ[1].astype(dtype)


def y_to_lstar(y) -> np.ndarray:
    """CIE L* from relative luminance Y (white Y_n = 1)."""
    y = np.asarray(y)
    return 116.0 * _f(y) - 16.0


def linear_to_lstar(rgb, dtype=np.float64) -> np.ndarray:
    """Linear sRGB → L* alone: the luminance channel every metric uses.

    Computed in ``dtype`` (float64 by default); pass ``np.float32`` for the
    similarity kernels, where 1e-4 L* is the accuracy asked for.
    """
    return y_to_lstar(luminance_y(rgb, dtype)).astype(dtype, copy=False)
