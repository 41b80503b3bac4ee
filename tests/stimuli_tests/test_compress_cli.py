"""`stimuli compress` / `stimuli sampling` end to end on tiny inputs (Section 9, Table 4, Figures 13-15)."""
import csv
import json
import math

import numpy as np
import pytest

from stimuli import cli
from stimuli.materials.btf import BTF
from stimuli.materials.directions import ring_subset, ubo81

TINY = """
[output]
dir = "out"
cache_dir = "cache"
[materials]
size = 8
per_ring = 2
supersample = 1
[quantize]
eps = [3, 9]
[render]
width = 24
height = 24
supersample = 1
n_lights = 8
env_height = 16
[compress]
r = 2
c = 3
scene = "sphere/grace"
experiment_scenes = ["sphere/point"]
"""


def _material(size=10, seed=0):
    """A structured BTF: bumpy Lambert + a glossy lobe + a coloured texture; 11 lights x 16 views."""
    rng = np.random.default_rng(seed)
    lights, views = ring_subset(ubo81(), 2), ring_subset(ubo81(), 3)
    y, x = np.mgrid[0:size, 0:size] * (2 * np.pi / size)
    h = np.sin(x + rng.uniform(0, 6)) + 0.6 * np.sin(2 * y + rng.uniform(0, 6))
    gy, gx = np.gradient(h, axis=(0, 1))
    n = np.stack([-gx, -gy, np.ones_like(h)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    alb = (0.25 + 0.2 * rng.random((size, size, 1))) * np.array([1.0, 0.8, 0.6])
    lv, vv = lights.vectors, views.vectors
    imgs = np.empty((len(views), len(lights), size, size, 3), np.float32)
    for v in range(len(views)):
        hv = lv + vv[v]
        hv /= np.linalg.norm(hv, axis=-1, keepdims=True)
        dif = np.clip(np.einsum("yxc,ic->iyx", n, lv), 0, None)
        spec = 0.5 * np.clip(np.einsum("yxc,ic->iyx", n, hv), 0, None) ** 20
        imgs[v] = alb[None] * dif[..., None] + spec[..., None]
    return BTF(imgs, lights, views, {"source": "test_compress_cli"})


@pytest.fixture
def setup(tmp_path):
    cfg = tmp_path / "config" / "tiny.toml"
    cfg.parent.mkdir()
    cfg.write_text(TINY)
    mats = [_material(seed=0).save(tmp_path / "bumpy"), _material(seed=1).save(tmp_path / "other")]
    return cfg, mats, tmp_path


def _scaling(tmp_path, **over):
    d = {"format": "btf-reduction-scaling", "version": 1, "metric_units": "sd", "cap": 6.0,
         "s": {"point": 0.3, "grace": 0.5}}
    d.update(over)
    p = tmp_path / "scaling.json"
    p.write_text(json.dumps(d))
    return p


def _rows(path):
    return list(csv.DictReader(open(path)))


def test_compress_end_to_end_renders_manifest_and_caches(setup, capsys):
    pytest.importorskip("mitsuba")
    from stimuli.manifest import image_path, read_manifest
    from stimuli.files import file_sha256
    cfg, mats, root = setup
    argv = ["compress", *map(str, mats), "--eps", "3", "--config", str(cfg)]
    assert cli.main(argv) == 0
    printed = capsys.readouterr().out
    assert "C.R. paper formula" in printed and "C.R. actual bytes" in printed and "sampling" in printed
    out = root / "out" / "compress"
    rows = _rows(out / "compression.csv")
    assert [(r["material"], r["method"]) for r in rows] == [("bumpy", "LPCA"), ("bumpy", "LPCA+"),
                                                          ("other", "LPCA"), ("other", "LPCA+")]
    for full, plus in (rows[0:2], rows[2:4]):
        assert int(full["k"]) == int(full["n_images"]) == 11 * 16 > int(plus["k"]) >= 1
        # fewer images compressed: a larger ratio by every accounting
        for key in ("ratio_paper", "ratio_paper_weights", "ratio_bytes"):
            assert float(plus[key]) > float(full[key])
        # every stored byte is counted, the substitution index for LPCA+ only
        for r in (full, plus):
            parts = sum(int(r[k]) for k in ("bytes_labels", "bytes_weights", "bytes_means", "bytes_eigvecs",
                                            "bytes_index"))
            assert parts == int(r["stored_bytes"])
            assert float(r["ratio_bytes"]) == pytest.approx(int(r["raw_bytes"]) / int(r["stored_bytes"]), rel=1e-5)
            assert float(r["dE_btf_mean"]) > 0 and float(r["dE_render_mean"]) >= 0
            assert r["render_scene"] == "sphere-grace" and r["from_cache"] == "False"
        assert int(full["bytes_index"]) == 0 and int(plus["bytes_index"]) == 11 * 16 * 2  # 176 images: int16
    # the index used is written, and it is the one of `stimuli quantize` at eps 3
    I = np.load(out / "indices" / "bumpy.npy")
    assert np.count_nonzero(I < 0) == int(rows[1]["k"])

    # the manifest: LPCA (reference) vs LPCA+ (test) for the experiment scene, files as hashed
    man = read_manifest(out / "manifest.csv")
    assert {(r["material"], r["object"], r["illumination"]) for r in man} == {
        ("bumpy", "sphere", "point"), ("other", "sphere", "point")}
    for r in man:
        assert r["pair_kind"] == "compression" and r["eps"] == 3.0
        assert r["reference_png"].endswith("lpca.png") and r["test_png"].endswith("lpca_plus.png")
        assert file_sha256(image_path(out / "manifest.csv", r["reference_png"])) == r["reference_sha256"]
        assert file_sha256(image_path(out / "manifest.csv", r["test_png"])) == r["test_sha256"]
        assert r["width"] == r["height"] == 24 and r["sigma3"] > 0
    de = _rows(out / "render_dE.csv")
    assert {(r["scene"], r["compared"]) for r in de} >= {("sphere-grace", "LPCA+ vs LPCA"), ("sphere-point", "LPCA")}
    for name in ("figure14_sphere-grace.png", "figure14_sphere-point.png", "sampling_maps.png",
                 "sampling_summary.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
    samp = _rows(out / "sampling.csv")
    assert [r["material"] for r in samp] == ["bumpy", "other"]
    assert all(0 <= float(r["frac_near_preserved"]) <= 1 for r in samp)
    assert not [p for p in out.rglob(".*tmp-*")]

    # second run: compressions and renders come from the cache, same numbers
    state = out / "stimuli" / "sphere-grace" / "bumpy" / "render.json"
    before = state.stat().st_mtime_ns
    assert cli.main(argv) == 0
    again = _rows(out / "compression.csv")
    assert all(r["from_cache"] == "True" for r in again)
    assert [r["ratio_bytes"] for r in again] == [r["ratio_bytes"] for r in rows]
    assert [r["dE_render_mean"] for r in again] == [r["dE_render_mean"] for r in rows]
    assert state.stat().st_mtime_ns == before
    assert "time and memory as measured then" in capsys.readouterr().out


def test_scaling_file_sets_each_materials_threshold(setup, capsys):
    cfg, mats, root = setup
    sc = _scaling(root)
    assert cli.main(["compress", str(mats[0]), "--scaling", str(sc), "--illumination", "grace",
                     "--no-render", "--config", str(cfg)]) == 0
    rows = _rows(root / "out" / "compress" / "compression.csv")
    st = _rows_stats(cfg, mats[0])
    want = min(0.5 * math.sqrt(st), 6.0)
    assert float(rows[0]["eps"]) == pytest.approx(want, rel=1e-5)
    assert "s(grace)" in rows[0]["eps_source"]
    assert not (root / "out" / "compress" / "manifest.csv").exists()
    # the mean over the file's illuminations without --illumination
    assert cli.main(["sampling", str(mats[0]), "--scaling", str(sc), "--config", str(cfg)]) == 0
    s = _rows(root / "out" / "sampling" / "sampling.csv")
    mean = (min(0.3 * math.sqrt(st), 6) + min(0.5 * math.sqrt(st), 6)) / 2
    assert float(s[0]["eps"]) == pytest.approx(mean, rel=1e-5)
    assert (root / "out" / "sampling" / "sampling_maps.png").is_file()


def _rows_stats(cfg, mat):
    from stimuli.materials.btf import load
    from stimuli.reduction.statistics import btf_statistics
    return btf_statistics(load(mat).images).sigma3


@pytest.mark.parametrize("extra, message", [
    (["--eps", "-1"], "--eps -1: expected a finite threshold"),
    (["--eps", "nan"], "--eps nan"),
    (["--eps", "3", "--illumination", "point"], "--illumination needs --scaling"),
    (["--scene", "teapot/point"], "unknown object 'teapot'"),
    (["--scene", "sphere/st_peters"], "unknown illumination 'st_peters'"),
    (["--eta", "-2"], "--eta -2"),
])
def test_bad_arguments_are_one_line_exit_2(setup, capsys, extra, message):
    cfg, mats, root = setup
    assert cli.main(["compress", str(mats[0]), "--config", str(cfg), *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (root / "out").exists()          # nothing was computed before the error


def test_bad_scaling_file_and_material_name_what_is_wrong(setup, capsys):
    cfg, mats, root = setup
    sc = _scaling(root, s={"point": "high"})
    assert cli.main(["compress", str(mats[0]), "--scaling", str(sc), "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert str(sc) in err and "s.point" in err
    sc = _scaling(root)
    assert cli.main(["sampling", str(mats[0]), "--scaling", str(sc), "--illumination", "st_peters",
                     "--config", str(cfg)]) == 2
    assert "s.st_peters: no such illumination" in capsys.readouterr().err
    assert cli.main(["compress", "--scaling", str(root / "nope.json"), "--config", str(cfg)]) == 2
    assert "nope.json: no such scaling file" in capsys.readouterr().err
    assert cli.main(["compress", "no_such_material", "--eps", "3", "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert "no_such_material" in err and "neither an existing file" in err
    assert cli.main(["compress", str(mats[0]), str(mats[0]), "--eps", "3", "--config", str(cfg)]) == 2
    assert "share an output name" in capsys.readouterr().err


def test_a_degenerate_s_is_refused_unless_accepted(setup, capsys, caplog):
    """An s that analyze marked degenerate (scaling.json version 2) stops `compress` / `sampling` before
    any work when the prediction would use it, with the file, the s and the way to accept it named;
    --accept-degenerate uses it and says so."""
    from stimuli.compression.pipeline import threshold_of
    from stimuli.config import load_config
    cfg, mats, root = setup
    why = "every input (3) is 'below' and enters as 0, so s = 0"
    sc = _scaling(root, version=2, degenerate={"point": why})
    for cmd, extra in (("compress", ["--illumination", "point"]), ("sampling", [])):   # its s, or the mean with it
        assert cli.main([cmd, str(mats[0]), "--scaling", str(sc), *extra, "--config", str(cfg)]) == 2
        err = capsys.readouterr().err
        assert f"{sc}: degenerate scaling (s.point: {why})" in err and "--accept-degenerate" in err
        assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (root / "out").exists()                                  # refused before any work
    c = load_config(cfg)
    assert threshold_of(c, scaling=str(sc), illumination="grace").scaling.s_for("grace") == 0.5   # the sound s
    rule = threshold_of(c, scaling=str(sc), accept_degenerate=True)
    assert "degenerate s(point) accepted" in rule.of(16.0)[1] and "degenerate s accepted" in caplog.text
    # the config can say it too, for a scaling named in [compress] scaling
    import dataclasses
    c2 = dataclasses.replace(c, compress=dataclasses.replace(c.compress, accept_degenerate=True))
    assert "degenerate s(point) accepted" in threshold_of(c2, scaling=str(sc)).of(16.0)[1]
    # a version-1 file (before the marks) is used as it always was
    assert threshold_of(c, scaling=str(_scaling(root))).scaling.degenerate == {}
