"""`stimuli make` end to end on a tiny config: synthesis, statistics, quantisation, caching."""
import csv
import logging
import shutil
from pathlib import Path

import numpy as np
import pytest

from fixtures.stimuli import write_tiny_config
from stimuli import cli

pytest.importorskip("mitsuba")


@pytest.fixture
def tiny_config(tmp_path):
    return write_tiny_config(tmp_path)


@pytest.fixture(scope="module")
def batch_build(tmp_path_factory):
    """The tiny build run once as a batch job (``make stimuli 2>build.log``): a fresh process with
    stderr a file.  Returns ``(root, returncode, log text)``; the tests that take it only read it."""
    import subprocess
    import sys
    cfg = write_tiny_config(tmp_path_factory.mktemp("batch"))
    log_path = cfg.parent / "build.log"
    with log_path.open("w") as err:
        r = subprocess.run([sys.executable, "-m", "stimuli.cli", "make", "-v", "--config", str(cfg)],
                           stdout=subprocess.DEVNULL, stderr=err, cwd=cfg.parent.parent)
    return cfg.parent.parent, r.returncode, log_path.read_text()


def _render_log(caplog):
    return [r.getMessage() for r in caplog.records if r.name == "stimuli.render"]


def test_make_writes_statistics_indices_figures_and_renders_stimuli_incrementally(tiny_config, caplog, capsys):
    """The statistics, indices and figures, and Section 6's stimuli: 2 scenes x 2 materials x 2 eps
    pairs, a manifest that points at real images; a second run re-uses the synthesised BTFs and
    the indices, says so and renders nothing; a changed material re-renders its scenes.
    (One test: each step needs the build before it.)"""
    from stimuli.manifest import image_path, read_manifest
    from stimuli.files import file_sha256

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

    # a second run re-uses both the synthesised BTFs and the indices, and says so, and renders nothing
    caplog.clear()
    before = {p: p.stat().st_mtime_ns for p in (root / "cache").rglob("images.npy")}
    pngs = {p: p.stat().st_mtime_ns for p in (root / "out" / "stimuli").rglob("*.png")}
    assert cli.main(["make", "--config", str(tiny_config)]) == 0
    assert "loading cached synthesis" in caplog.text and "cache hit" in caplog.text
    assert "synthesising" not in caplog.text
    assert before == {p: p.stat().st_mtime_ns for p in (root / "cache").rglob("images.npy")}
    assert not [p for p in root.rglob(".*tmp-*")]                # no temporary files are left anywhere
    assert any("up to date; nothing rendered" in m for m in _render_log(caplog))
    assert pngs == {p: p.stat().st_mtime_ns for p in (root / "out" / "stimuli").rglob("*.png")}

    # change one material: the exposure of a scene depends on all its materials, so every
    # group of both scenes is rendered again (and nothing else is)
    tiny_config.write_text(tiny_config.read_text().replace('"leather_dark"', '"wood_dark"'))
    caplog.clear()
    assert cli.main(["make", "--config", str(tiny_config)]) == 0
    msgs = _render_log(caplog)
    assert any("4 of 4 (scene, material) groups to render" in m for m in msgs)
    rendered = {m.split(":")[0] for m in msgs if "images in" in m}
    assert rendered == {f"sphere-{s} / {m}" for s in ("point", "grace") for m in ("impalla", "wood_dark")}
    assert {r["material"] for r in read_manifest(manifest)} == {"impalla", "wood_dark"}
    assert not [p for p in root.rglob(".*tmp-*")]


def _corners(a, c=3):
    return np.concatenate([a[:c, :c], a[:c, -c:], a[-c:, :c], a[-c:, -c:]]).reshape(-1, 3)


def test_one_exposure_per_scene_same_background_png_is_srgb_of_exr(batch_build):
    """Item 1 of issue 14: all stimuli of a scene share one exposure, so the environment
    behind the object is the same in each; the PNG is sRGB(exposure x EXR) within one step;
    the clipped shares are written and below the limit."""
    import OpenEXR
    from PIL import Image
    from stimuli.colour import linear_to_srgb
    from stimuli.manifest import image_path, read_manifest

    root, returncode, log = batch_build
    assert returncode == 0, log
    manifest = root / "out" / "manifest.csv"
    rows = read_manifest(manifest)
    for ill in ("point", "grace"):
        scene = [r for r in rows if r["illumination"] == ill]
        assert len({r["exposure"] for r in scene}) == 1, ill
        corners = []
        for r in scene:
            for kind in ("reference", "test"):
                with Image.open(image_path(manifest, r[f"{kind}_png"])) as im:
                    png = np.asarray(im.convert("RGB")).astype(int)
                with OpenEXR.File(str(image_path(manifest, r[f"{kind}_exr"]))) as f:
                    exr = np.asarray(f.channels()["RGB"].pixels, np.float64)
                want = np.rint(255 * linear_to_srgb(np.clip(r["exposure"] * exr, 0, 1)))
                assert np.abs(png - want).max() <= 1
                corners.append(_corners(png).mean())
                assert 0 <= r[f"clipped_{kind}"] <= 0.05
        assert max(corners) - min(corners) <= 2, (ill, corners)


def test_bad_scene_is_a_clear_error_before_any_work(tiny_config, capsys):
    tiny_config.write_text(tiny_config.read_text().replace('"sphere/grace"', '"teapot/grace"'))
    assert cli.main(["make", "--config", str(tiny_config)]) == 2
    err = capsys.readouterr().err
    assert "render.scenes[1]" in err and "teapot" in err and "Traceback" not in err
    assert not (tiny_config.parent.parent / "cache").exists()


def test_a_log_file_has_whole_lines_only(batch_build):
    """With stderr a file (a batch job, ``make stimuli 2>build.log``) no progress bar redraws into the
    log: every line is one whole log record, none glued onto a bar (``…leather_light]stimuli.render: …``)."""
    import re
    root, returncode, text = batch_build
    assert returncode == 0, text
    assert "\r" not in text and "\x1b[" not in text
    lines = text.splitlines()
    record = re.compile(r"^[A-Za-z_][\w.]*: \S")
    assert lines and all(record.match(line) for line in lines), [ln for ln in lines if not record.match(ln)]
    assert not [ln for ln in lines if re.search(r"\w\]?stimuli\.\w+: ", ln[1:])]   # no record inside a line
    # the progress is still there, as whole lines: the render bar's last line
    assert any(re.match(r"stimuli\.progress: stimuli: rendering: \d+/\d+ img \(100 %\)", ln) for ln in lines)


def _lab(srgb8):
    """CIE LAB (D65) of 8-bit sRGB, written out here (independent of stimuli.colour)."""
    c = srgb8 / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    M = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]])
    xyz = lin @ M.T / np.array([0.9505, 1.0, 1.089])
    f = np.where(xyz > (6 / 29) ** 3, np.cbrt(xyz), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.stack([116 * f[..., 1] - 16, 500 * (f[..., 0] - f[..., 1]), 200 * (f[..., 1] - f[..., 2])], -1)


def _lstar(rgb):
    y = np.asarray(rgb, np.float64) @ np.array([0.2126, 0.7152, 0.0722])
    return np.where(y > (6 / 29) ** 3, 116 * np.cbrt(y) - 16, y * (29 / 3) ** 3)


def test_realised_difference_columns_match_an_independent_computation(batch_build):
    """Item 2 of issue 14: per stimulus the BTF's mean L* error of the reconstruction and
    the displayed pair's mean dE*ab over the object are manifest columns, equal to a
    computation from the files themselves; falling steps are flagged in the log."""
    import OpenEXR
    from PIL import Image
    from stimuli.manifest import falling_steps, image_path, read_manifest
    from stimuli.materials.btf import load

    root, returncode, log = batch_build
    assert returncode == 0, log
    manifest = root / "out" / "manifest.csv"
    rows = read_manifest(manifest)

    def read(r, col):
        p = image_path(manifest, r[col])
        if p.suffix == ".exr":
            with OpenEXR.File(str(p)) as f:
                return np.asarray(f.channels()["RGB"].pixels, np.float64)
        with Image.open(p) as im:
            return np.asarray(im.convert("RGB")).astype(np.float64)

    btfs = {p.name.split("-")[0]: load(p) for p in (root / "cache" / "materials").iterdir()}
    for r in rows:
        # the object: where the materials' full-data EXRs differ or are black (one sample per
        # pixel, and the same, never black, background radiance behind every material of a scene)
        others = [o for o in rows if o["illumination"] == r["illumination"] and o["material"] != r["material"]]
        mine, other = read(r, "reference_exr"), read(others[0], "reference_exr")
        obj = (mine != other).any(-1) | ((mine == 0) & (other == 0)).all(-1)
        assert 0.2 < obj.mean() < 0.8
        de = np.linalg.norm(_lab(read(r, "reference_png")[obj]) - _lab(read(r, "test_png")[obj]), axis=-1)
        assert r["delta_e"] == pytest.approx(de.mean(), rel=1e-3, abs=1e-3)
        btf = btfs[r["material"]]
        I = np.load(root / "out" / "quantize" / r["material"] / f"index_eps{r['eps']:g}.npy")
        src = np.where(I < 0, np.arange(I.size), I)
        flat = np.asarray(btf.images, np.float64).reshape(btf.n_images, -1, 3)     # m = v*ni + i
        err = np.abs(_lstar(flat) - _lstar(flat[src])).mean()
        assert r["lstar_error"] == pytest.approx(err, rel=1e-4, abs=1e-4)
        assert r["lstar_error"] > 0 and r["delta_e"] > 0
    warned = [line for line in log.splitlines() if "not monotone in eps" in line]     # the build's log (-v)
    steps = falling_steps(rows, "delta_e") + falling_steps(rows, "lstar_error", ("material",))
    assert len(warned) == len(steps) + bool(steps)


def test_a_stimulus_that_clips_too_much_is_refused(tiny_config, capsys):
    tiny_config.write_text(tiny_config.read_text() + "exposure_percentile = 50.0\nmax_clipped = 0.01\n")
    assert cli.main(["make", "--config", str(tiny_config)]) == 2
    err = capsys.readouterr().err
    assert "render.max_clipped = 1 %" in err and "of the object's pixels clip" in err
    assert "sphere-point / " in err and "Traceback" not in err
    assert not (tiny_config.parent.parent / "out" / "manifest.csv").exists()


def _spy(monkeypatch, owners, name, note):
    """Put a function that calls ``note(*args)`` and then the original ``name`` in place of it on each of
    ``owners`` (the first one holds the original)."""
    original = getattr(owners[0], name)

    def spy(*a, **k):
        note(*a, **k)
        return original(*a, **k)
    for owner in owners:
        monkeypatch.setattr(owner, name, spy)


class _Calls:
    """What a build drew, rendered and hashed: monkeypatched counters (issue 19)."""

    def __init__(self, monkeypatch, out):
        from stimuli import files, pipeline
        from stimuli.reduction import figures, statistics_table
        from stimuli.render import contact_sheet as cs
        from stimuli.render import pipeline as rp
        self.figures, self.lines, self.shaded = [], [], []
        self._sheets, self._traced, self._hashed, self._stored = [], [], [], []
        _spy(monkeypatch, (figures, statistics_table), "save_figure",
             lambda fig, path: self.figures.append(Path(path).relative_to(out).as_posix()))
        _spy(monkeypatch, (pipeline,), "contact_sheet", lambda *a, **k: self._sheets.append(a))
        _spy(monkeypatch, (cs,), "draw_line", lambda key, *a, **k: self.lines.append("-".join(key)))
        _spy(monkeypatch, (rp,), "shade", lambda geom, *a, **k: self.shaded.append(geom.spec.name))
        _spy(monkeypatch, (rp,), "trace", lambda *a, **k: self._traced.append(a))
        _spy(monkeypatch, (files, rp), "file_sha256", lambda path: self._hashed.append(path))
        # every hash computed (or output written) is stored
        _spy(monkeypatch, (files.HashRecord,), "store", lambda rec, *a, **k: self._stored.append(rec))

    sheets = property(lambda self: len(self._sheets))
    traced = property(lambda self: len(self._traced))
    hashed = property(lambda self: len(self._hashed))
    stored = property(lambda self: len(self._stored))


def _outputs(out):
    return {p.relative_to(out).as_posix(): (p.stat().st_ino, p.stat().st_mtime_ns)
            for p in out.rglob("*") if p.is_file() and p.name != ".build.lock"}


def test_a_second_build_renders_draws_and_hashes_nothing(tiny_config, caplog, monkeypatch):
    """Issue 19: figures, tables, the manifest and the contact sheet are outputs keyed by their
    inputs, and files are re-hashed only when their stat fingerprint changed, so a build with
    nothing changed traces, shades, draws, hashes and writes nothing, and says what it skipped."""
    root = tiny_config.parent.parent
    out = root / "out"
    assert cli.main(["make", "--config", str(tiny_config)]) == 0
    before = _outputs(out)
    calls = _Calls(monkeypatch, out)
    caplog.clear()
    caplog.set_level(logging.INFO)
    assert cli.main(["make", "--config", str(tiny_config)]) == 0
    assert (calls.figures, calls.sheets, calls.lines, calls.shaded, calls.traced) == ([], 0, [], [], 0)
    assert (calls.hashed, calls.stored) == (0, 0)
    assert _outputs(out) == before                  # nothing rewritten, not even the same bytes
    text = caplog.text
    for what in ("impalla: quantize outputs: 7 of 7 outputs up to date, not redrawn",
                 "quantize summary: 2 of 2 outputs up to date", "statistics.csv and .png",
                 "contact_sheet.png up to date, not rebuilt", "up to date; nothing rendered"):
        assert what in text, what

    # an output deleted or edited by hand is written again (its fingerprint changed), alone
    (out / "quantize" / "impalla" / "maps.png").unlink()
    (out / "statistics.csv").write_text("edited\n")
    assert cli.main(["make", "--config", str(tiny_config)]) == 0
    assert calls.figures == ["quantize/impalla/maps.png"] and calls.sheets == 0 and calls.shaded == []
    assert (out / "statistics.csv").read_text().startswith("material,")


def test_touching_one_material_redraws_its_figures_and_its_scenes(tiny_config, caplog, monkeypatch):
    """Issue 19: a changed recipe redraws that material's figures and the figures over all
    materials, re-renders every group of its scenes (one exposure per scene) and rebuilds
    the contact sheet; the other material's outputs are not touched."""
    import dataclasses
    from stimuli.manifest import read_manifest
    from stimuli.materials.synth import RECIPES

    root = tiny_config.parent.parent
    out = root / "out"
    assert cli.main(["make", "--config", str(tiny_config)]) == 0
    before = _outputs(out)
    old_rows = {r["stimulus_id"]: r for r in read_manifest(out / "manifest.csv")}
    # the edited recipe: a new synthesis (its cache key would change with the recipe's source)
    monkeypatch.setitem(RECIPES, "leather_dark", dataclasses.replace(RECIPES["leather_dark"],
                                                                     albedo=(0.3, 0.1, 0.05)))
    for p in (root / "cache" / "materials").glob("leather_dark-*.btf"):
        shutil.rmtree(p)
    calls = _Calls(monkeypatch, out)
    caplog.clear()
    caplog.set_level(logging.INFO)
    assert cli.main(["make", "--config", str(tiny_config)]) == 0
    assert sorted(calls.figures) == sorted(
        [f"quantize/leather_dark/{f}" for f in ("map_eps3.png", "map_eps9.png", "maps.png", "k_vs_eps.png")]
        + ["quantize/k_vs_eps.png", "statistics.png"])
    # the sheet is rebuilt; of its rows, those whose images (or values) changed are drawn again:
    # leather_dark's, and impalla's where the new exposure changed its pixels
    assert calls.sheets == 1
    shown = ("reference_sha256", "test_sha256", "lstar_error", "delta_e")
    changed_rows = {"-".join((r["object"] + "-" + r["illumination"], r["material"]))
                    for r in read_manifest(out / "manifest.csv")
                    if tuple(r[c] for c in shown) != tuple(old_rows[r["stimulus_id"]][c] for c in shown)}
    assert {"sphere-point-leather_dark", "sphere-grace-leather_dark"} <= changed_rows
    assert sorted(calls.lines) == sorted(changed_rows)
    rendered = {m.getMessage().split(":")[0] for m in caplog.records if "images in" in m.getMessage()}
    assert rendered == {f"sphere-{s} / {m}" for s in ("point", "grace") for m in ("impalla", "leather_dark")}
    after = _outputs(out)
    changed = {p for p in after if before.get(p) != after[p]}
    assert not {p for p in changed if p.startswith("quantize/impalla/")}
    assert {p for p in changed if p.startswith("quantize/leather_dark/")} == {
        f"quantize/leather_dark/{f}" for f in ("index_eps3.npy", "index_eps9.npy", "k.csv", "map_eps3.png",
                                               "map_eps9.png", "maps.png", "k_vs_eps.png")}
    assert "impalla: quantize outputs: 7 of 7 outputs up to date" in caplog.text


def test_a_changed_scene_redraws_only_its_contact_sheet_rows(tiny_config, caplog, monkeypatch):
    """Issue 19: the contact sheet is rebuilt from rows kept in the cache by their keys, so a
    scene that changes has its rows drawn again (its PNGs decoded) and no other scene's."""
    root = tiny_config.parent.parent
    assert cli.main(["make", "--config", str(tiny_config)]) == 0
    tiny_config.write_text(tiny_config.read_text().replace('"sphere/grace"', '"sphere/grassplain"'))
    calls = _Calls(monkeypatch, root / "out")
    caplog.set_level(logging.INFO)
    assert cli.main(["make", "--config", str(tiny_config)]) == 0
    assert set(calls.shaded) == {"sphere-grassplain"} and calls.figures == []
    assert calls.sheets == 1
    assert sorted(calls.lines) == ["sphere-grassplain-impalla", "sphere-grassplain-leather_dark"]
