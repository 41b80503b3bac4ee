"""`stimuli make` end to end on a tiny config: synthesis, statistics, quantisation, caching."""
import csv
import logging

import pytest

from stimuli import cli

pytest.importorskip("mitsuba")


@pytest.fixture
def tiny_config(tmp_path):
    p = tmp_path / "config" / "tiny.toml"
    p.parent.mkdir()
    p.write_text("""
[output]
dir = "out"
cache_dir = "cache"
[materials]
names = ["impalla", "leather_dark"]
size = 8
per_ring = 2
supersample = 1
[quantize]
eps = [3, 9]
[render]
scenes = ["sphere/point", "sphere/grace"]
width = 24
height = 24
supersample = 1
n_lights = 8
env_height = 16
thumbnail = 24
""")
    return p


def test_make_writes_statistics_indices_and_figures(tiny_config, caplog, capsys):
    root = tiny_config.parent.parent
    caplog.set_level(logging.INFO)
    assert cli.main(["make", "--config", str(tiny_config)]) == 0
    rows = {r["material"]: r for r in csv.DictReader((root / "out" / "statistics.csv").open())}
    assert set(rows) == {"impalla", "leather_dark"}
    for r in rows.values():
        assert int(r["ni"]) == int(r["nv"]) == 11
        assert int(r["k_eps3"]) >= int(r["k_eps9"]) >= 1
    q = root / "out" / "quantize"
    for name in rows:
        for f in ("index_eps3.npy", "index_eps9.npy", "k.csv", "maps.png", "k_vs_eps.png"):
            assert (q / name / f).stat().st_size > 0
    assert (q / "k_vs_eps.png").stat().st_size > 0
    assert (root / "out" / "statistics.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "sigma3" in capsys.readouterr().out

    # a second run re-uses both the synthesised BTFs and the indices, and says so
    caplog.clear()
    before = {p: p.stat().st_mtime_ns for p in (root / "cache").rglob("images.npy")}
    assert cli.main(["make", "--config", str(tiny_config)]) == 0
    assert "loading cached synthesis" in caplog.text and "cache hit" in caplog.text
    assert "synthesising" not in caplog.text
    assert before == {p: p.stat().st_mtime_ns for p in (root / "cache").rglob("images.npy")}
    # no temporary files are left anywhere
    assert not [p for p in root.rglob(".*tmp-*")]


def _render_log(caplog):
    return [r.getMessage() for r in caplog.records if r.name == "stimuli.render"]


def test_make_renders_stimuli_incrementally(tiny_config, caplog):
    """Section 6's stimuli: 2 scenes x 2 materials x 2 eps pairs, a manifest that
    points at real images, and a second run that renders nothing."""
    from stimuli.manifest import image_path, read_manifest
    from stimuli.files import file_sha256

    root = tiny_config.parent.parent
    caplog.set_level(logging.INFO)
    assert cli.main(["make", "--config", str(tiny_config)]) == 0
    manifest = root / "out" / "manifest.csv"
    rows = read_manifest(manifest)
    assert len(rows) == 2 * 2 * 2
    assert {(r["object"], r["illumination"]) for r in rows} == {("sphere", "point"), ("sphere", "grace")}
    for r in rows:
        for col in ("reference_png", "test_png", "reference_exr", "test_exr"):
            assert image_path(manifest, r[col]).is_file()
        assert file_sha256(image_path(manifest, r["test_png"])) == r["test_sha256"]
        assert r["width"] == r["height"] == 24 and 1 <= r["k"] <= r["n_images"] == 121
        assert r["sigma3"] > 0 and r["exposure"] > 0
    from PIL import Image
    with Image.open(image_path(manifest, rows[0]["reference_png"])) as im:
        assert im.size == (24, 24) and im.mode == "RGB"
    assert (root / "out" / "contact_sheet.png").read_bytes()[:4] == b"\x89PNG"
    # both images of a pair share the full render's exposure
    assert len({r["exposure"] for r in rows if r["material"] == "impalla" and r["illumination"] == "point"}) == 1

    caplog.clear()
    pngs = {p: p.stat().st_mtime_ns for p in (root / "out" / "stimuli").rglob("*.png")}
    assert cli.main(["make", "--config", str(tiny_config)]) == 0
    assert any("up to date; nothing rendered" in m for m in _render_log(caplog))
    assert pngs == {p: p.stat().st_mtime_ns for p in (root / "out" / "stimuli").rglob("*.png")}

    # change one material: only its groups are rendered again
    tiny_config.write_text(tiny_config.read_text().replace('"leather_dark"', '"wood_dark"'))
    caplog.clear()
    assert cli.main(["make", "--config", str(tiny_config)]) == 0
    msgs = _render_log(caplog)
    assert any("2 of 4 (scene, material) groups to render" in m for m in msgs)
    rendered = {m.split(":")[0] for m in msgs if "images in" in m}
    assert rendered == {"sphere-point / wood_dark", "sphere-grace / wood_dark"}
    assert {r["material"] for r in read_manifest(manifest)} == {"impalla", "wood_dark"}
    impalla = [p for p in pngs if "impalla" in str(p)]
    assert all(p.stat().st_mtime_ns == pngs[p] for p in impalla)
    assert not [p for p in root.rglob(".*tmp-*")]


def test_bad_scene_is_a_clear_error_before_any_work(tiny_config, capsys):
    tiny_config.write_text(tiny_config.read_text().replace('"sphere/grace"', '"teapot/grace"'))
    assert cli.main(["make", "--config", str(tiny_config)]) == 2
    err = capsys.readouterr().err
    assert "render.scenes[1]" in err and "teapot" in err and "Traceback" not in err
    assert not (tiny_config.parent.parent / "cache").exists()


def test_a_log_file_has_whole_lines_only(tiny_config):
    """With stderr a file (a batch job, ``make stimuli 2>build.log``) no progress bar redraws into the
    log: every line is one whole log record, none glued onto a bar (``…leather_light]stimuli.render: …``)."""
    import re
    import subprocess
    import sys
    log_path = tiny_config.parent / "build.log"
    with log_path.open("w") as err:
        r = subprocess.run([sys.executable, "-m", "stimuli.cli", "make", "-v", "--config", str(tiny_config)],
                           stdout=subprocess.DEVNULL, stderr=err, cwd=tiny_config.parent.parent)
    text = log_path.read_text()
    assert r.returncode == 0, text
    assert "\r" not in text and "\x1b[" not in text
    lines = text.splitlines()
    record = re.compile(r"^[A-Za-z_][\w.]*: \S")
    assert lines and all(record.match(line) for line in lines), [ln for ln in lines if not record.match(ln)]
    assert not [ln for ln in lines if re.search(r"\w\]?stimuli\.\w+: ", ln[1:])]   # no record inside a line
    # the progress is still there, as whole lines: the render bar's last line
    assert any(re.match(r"stimuli\.progress: stimuli: rendering: \d+/\d+ img \(100 %\)", ln) for ln in lines)
