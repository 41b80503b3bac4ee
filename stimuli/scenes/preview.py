"""A preview of a light probe with its point lights marked: how an operator checks an illumination.

Section 6 lights the objects by measured environments "approximated by a set of
144 discrete point-lights".  Before a new probe (an ``.hdr`` or ``.exr`` named in
``[illuminations]``) is used for stimuli, its operator should see it the way the
renderer does: the lat-long map in this project's convention (+Y up, θ from the
zenith down, φ = 0 along −Z at the left edge, the image centre along +Z; see
:mod:`stimuli.scenes.envmap`), with the median-cut lights
(:func:`stimuli.scenes.lights.median_cut`) drawn where they are and as large as
their share of the power.  A probe stored upside down, mirrored or rotated shows
its sky at the bottom or its sun in the wrong place; a probe in the wrong units
shows in the printed irradiance.

``stimuli probe NAME|FILE`` writes it (:func:`write_preview`).
"""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from stimuli.colour import linear_to_srgb, luminance_y
from stimuli.files import atomic_write_bytes
from stimuli.scenes.envmap import direction_to_pixel
from stimuli.scenes.lights import EnvLights


def display_image(env: np.ndarray, percentile: float = 99.0) -> np.ndarray:
    """The map as an sRGB float image in [0, 1]: exposed so the ``percentile`` of luminance is white.

    A probe's sun is thousands of times brighter than its sky; exposing for a high
    percentile instead of the maximum keeps the sky and the ground readable (the
    sun clips, and its light is marked anyway).
    """
    env = np.asarray(env, np.float64)
    y = luminance_y(env)
    ref = float(np.percentile(y, percentile)) if np.any(y > 0) else 1.0
    ref = ref if ref > 0 else float(y.max()) or 1.0
    return np.clip(linear_to_srgb(np.clip(env / ref, 0.0, 1.0)), 0.0, 1.0)


def light_positions(lights: EnvLights, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """``(θ, φ)`` in degrees of each light on the map (the preview's axes)."""
    row, col = direction_to_pixel(lights.directions, height, width)
    theta = row * 180.0 / (height - 1)
    phi = np.mod((col + 0.5) * 360.0 / width, 360.0)
    return theta, phi


def summary(env: np.ndarray, lights: EnvLights) -> dict:
    """What the preview prints: size, light count, total irradiance and how concentrated it is."""
    y = luminance_y(np.asarray(lights.power, np.float64))
    total = float(y.sum())
    share = np.sort(y)[::-1] / total if total > 0 else np.zeros(len(y))
    up = lights.directions[:, 1] > 0
    return {"height": int(env.shape[0]), "width": int(env.shape[1]), "lights": len(lights),
            "irradiance_Y": total, "brightest_share": float(share[0]) if len(share) else 0.0,
            "top10_share": float(share[:10].sum()), "upper_share": float(y[up].sum() / total) if total > 0 else 0.0}


def preview_png(env: np.ndarray, lights: EnvLights, title: str = "") -> bytes:
    """PNG bytes of the preview: the map on θ/φ axes, each light a circle of area ∝ its power."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    H, W = env.shape[:2]
    theta, phi = light_positions(lights, H, W)
    y = luminance_y(np.asarray(lights.power, np.float64))
    area = 400.0 * y / y.max() if y.max() > 0 else np.full(len(y), 20.0)
    s = summary(env, lights)
    fig, ax = plt.subplots(figsize=(10, 5.8), dpi=100)
    ax.imshow(display_image(env), extent=(0, 360, 180, 0), aspect="auto", interpolation="nearest")
    for y0, y1, x0, x1 in np.asarray(lights.regions):
        t0, t1 = y0 * 180.0 / (H - 1), (y1 - 1) * 180.0 / (H - 1)
        ax.add_patch(plt.Rectangle((x0 * 360.0 / W, t0), (x1 - x0) * 360.0 / W, max(t1 - t0, 0.5),
                                   fill=False, lw=0.4, ec=(1, 1, 1, 0.35)))
    ax.scatter(phi, theta, s=np.maximum(area, 6.0), facecolors="none", edgecolors="#ff3030", linewidths=1.2)
    for k in range(min(5, len(y))):                  # lights are sorted brightest first
        ax.annotate(str(k), (phi[k], theta[k]), xytext=(4, -4), textcoords="offset points", color="#ff3030",
                    fontsize=8)
    ax.axhline(90.0, color="w", lw=0.6, ls=":")
    ax.set_xlim(0, 360)
    ax.set_ylim(180, 0)
    ax.set_xticks([0, 90, 180, 270, 360], ["0\n−Z", "90\n+X", "180\n+Z (centre)", "270\n−X", "360\n−Z"])
    ax.set_yticks([0, 45, 90, 135, 180], ["0 +Y (zenith)", "45", "90 horizon", "135", "180 nadir"])
    ax.set_xlabel("φ (degrees)")
    ax.set_ylabel("θ from the zenith (degrees)")
    ax.set_title(f"{title}\n{s['width']}×{s['height']} px, {s['lights']} lights; irradiance Y = "
                 f"{s['irradiance_Y']:.3g}; brightest light {100 * s['brightest_share']:.1f} %, "
                 f"10 brightest {100 * s['top10_share']:.0f} %, upper hemisphere "
                 f"{100 * s['upper_share']:.0f} %", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def write_preview(path, env: np.ndarray, lights: EnvLights, title: str = "") -> Path:
    """Write the preview PNG to ``path`` (atomically); returns the path."""
    return atomic_write_bytes(Path(path), preview_png(env, lights, title))


__all__ = ["display_image", "light_positions", "summary", "preview_png", "write_preview"]
