"""`stimuli probe`: a light probe's preview with its point lights marked (stimuli.scenes.preview)."""

import numpy as np
import pytest
from PIL import Image

from stimuli import cli
from stimuli.colour import luminance_y
from stimuli.files import LOCK_NAME
from stimuli.scenes import envmap, lights as envlights
from stimuli.scenes.preview import display_image, light_positions, summary


def _probe_with_a_sun(height=32, theta_deg=60.0, phi_deg=90.0):
    """A dim uniform sky with one bright 3x3 'sun' at (θ, φ)."""
    env = np.full((height, 2 * height, 3), 0.05, np.float32)
    row = round(theta_deg / 180.0 * (height - 1))
    col = round(phi_deg / 360.0 * 2 * height - 0.5)
    env[row - 1:row + 2, col - 1:col + 2] = 400.0
    return env


def test_the_brightest_light_is_drawn_where_the_sun_is():
    env = _probe_with_a_sun(theta_deg=60.0, phi_deg=90.0)
    lights = envlights.median_cut(env, 16)
    theta, phi = light_positions(lights, *env.shape[:2])
    assert theta[0] == pytest.approx(60.0, abs=6.0) and phi[0] == pytest.approx(90.0, abs=6.0)   # a pixel: 5.8°
    s = summary(env, lights)
    power = float(luminance_y(envmap.total_power(env)))
    assert s["irradiance_Y"] == pytest.approx(power, rel=1e-9)          # the lights carry the map's power
    sun = envmap.direction(np.radians(60.0), np.radians(90.0))
    near = np.degrees(np.arccos(np.clip(lights.directions @ sun, -1, 1))) < 15.0   # the 3x3 px sun: ±9°
    y = luminance_y(lights.power)
    assert y[near].sum() / y.sum() > 0.9                                # the sun's lights, where it is
    assert s["upper_share"] > 0.9 and s["lights"] == 16


def test_display_image_exposes_a_high_percentile_to_white():
    env = _probe_with_a_sun()
    img = display_image(env)
    assert img.shape == env.shape and img.min() >= 0.0 and img.max() <= 1.0
    assert img[0, 0, 0] == pytest.approx(1.0)                            # the sky is readable, the sun clips
    assert np.all(display_image(np.zeros((4, 8, 3))) == 0.0)             # an all-black map: no NaN


def test_probe_command_writes_a_preview_of_a_file_and_of_a_configured_name(tmp_path, tmp_config, capsys):
    f = envmap.write_rgbe(tmp_path / "sun.hdr", _probe_with_a_sun())
    out = tmp_path / "prev"
    assert cli.main(["probe", str(f), "grace", "--out", str(out), "--config", str(tmp_config)]) == 0
    printed = capsys.readouterr().out
    assert "sun: 64x32 px, 144 lights" in printed and "grace: " in printed
    for name in ("sun", "grace"):
        with Image.open(out / f"{name}.png") as im:
            assert im.format == "PNG" and im.size[0] >= 800
    assert not [p for p in out.iterdir() if p.name.startswith(".") and p.name != LOCK_NAME]   # atomically
    # without names: every configured illumination, under the output folder
    assert cli.main(["probe", "--config", str(tmp_config)]) == 0
    written = (tmp_config.parent.parent / "out" / "illuminations").iterdir()
    assert sorted(p.name for p in written if p.name != LOCK_NAME) == ["grace.png", "grassplain.png"]


def test_probe_command_refuses_an_unknown_probe(tmp_config, capsys):
    assert cli.main(["probe", "nowhere.hdr", "--config", str(tmp_config)]) == 2
    err = capsys.readouterr().err
    assert "probe 'nowhere.hdr': not an [illuminations] name" in err and "Traceback" not in err
