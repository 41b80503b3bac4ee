"""The caches can be trusted: content hashes verified (by stat fingerprint), the schema checked,
and the temporary files of killed builds cleaned by the next build (docs/architecture.md, "Caches").

Real files throughout, and real second processes: one killed with SIGKILL half-way through an
atomic write, one holding the build lock while another build cleans.
"""
from __future__ import annotations

import io
import json
import logging
import os
import re
import select
import signal
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from stimuli import cli, files
from stimuli.config import MaterialsConfig
from stimuli.materials import btf as btf_mod
from stimuli.materials import resolve, synth
from stimuli.materials.btf import BTF, BTFError
from stimuli.materials.directions import ring_subset, ubo81

ROOT = Path(__file__).resolve().parents[2]


def overwrite_in_place(cache: Path, images: np.ndarray) -> None:
    """What a user or a stray script does: new values into the same images.npy (same inode)."""
    f = cache / "images.npy"
    ino, size = f.stat().st_ino, f.stat().st_size
    with open(f, "r+b") as fh:                # no truncation, no new inode: np.save would do the same
        fh.write(files.npy_bytes(images))
    assert f.stat().st_ino == ino and f.stat().st_size == size


# --------------------------------------------------------------------------- item 7: verified hash
def test_a_cache_changed_in_place_is_not_trusted(tmp_path, small_btf):
    p = small_btf.save(tmp_path / "mat")
    overwrite_in_place(p, small_btf.images[::-1].copy())
    with pytest.raises(BTFError, match=r"images\.npy: content: hashes to .* but meta\.json records"):
        btf_mod.load(p)


def test_edited_directions_are_not_trusted(tmp_path, small_btf):
    p = small_btf.save(tmp_path / "mat")
    meta = json.loads((p / "meta.json").read_text())
    meta["views"]["phi"][1] += 30.0            # same count, another direction
    (p / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(BTFError, match=r"images\.npy: content: .*directions changed"):
        btf_mod.load(p)


def test_the_hash_is_computed_only_when_a_fingerprint_changed(tmp_path, small_btf, monkeypatch):
    p = small_btf.save(tmp_path / "mat")
    calls, want = [], small_btf.content_hash()
    real = BTF.content_hash
    monkeypatch.setattr(BTF, "content_hash", lambda self: calls.append(1) or real(self))
    assert btf_mod.stored_hash(btf_mod.load(p)) == want and calls == []   # save recorded it
    assert btf_mod.stored_hash(btf_mod.load(p)) == want and calls == []
    st = (p / "images.npy").stat()
    os.utime(p / "images.npy", ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))   # touched
    assert btf_mod.stored_hash(btf_mod.load(p)) == want and calls == [1]      # checked again
    assert btf_mod.stored_hash(btf_mod.load(p)) == want and calls == [1]      # and remembered
    # a rewrite whose mtime is set back still changes the ctime, which nothing can set back
    st = (p / "images.npy").stat()
    overwrite_in_place(p, small_btf.images * 0.5)
    os.utime(p / "images.npy", ns=(st.st_atime_ns, st.st_mtime_ns))
    with pytest.raises(BTFError, match="content"):
        btf_mod.load(p)


def test_hash_unless_unchanged_is_a_general_file_hash(tmp_path):
    """The helper the PNG/EXR hashing of the no-op build reuses: sha256 by default, one
    small record for many files, nothing hashed twice while the files stay as they are."""
    a, b = tmp_path / "a.png", tmp_path / "sub" / "b.exr"
    b.parent.mkdir()
    a.write_bytes(b"a" * 1000)
    b.write_bytes(b"b" * 10)
    rec = files.HashRecord(tmp_path / "hashes.json")
    assert files.hash_unless_unchanged(a, rec) == (files.file_sha256(a), True)
    assert files.hash_unless_unchanged(b, rec) == (files.file_sha256(b), True)
    assert rec.save()
    rec = files.HashRecord(tmp_path / "hashes.json")
    assert set(rec.entries) == {"a.png", "sub/b.exr"}
    assert files.hash_unless_unchanged(a, rec) == (files.file_sha256(a), False)
    b.write_bytes(b"c" * 10)                   # same size, new content
    assert files.hash_unless_unchanged(b, rec) == (files.file_sha256(b), True)
    (tmp_path / "hashes.json").write_text("not json")   # a damaged record trusts nothing
    assert files.hash_unless_unchanged(a, tmp_path / "hashes.json")[1] is True


def fake_synthesize(calls):
    def synthesize(name, size=64, lights=None, views=None, supersample=2, seed=2008, progress=False,
                   out=None):
        calls.append(name)
        rng = np.random.default_rng(zlib.crc32(name.encode()) + seed)
        imgs = rng.random((len(views), len(lights), size, size, 3)).astype(np.float32)
        if out is not None:          # the real one fills the caller's array (a memory map)
            out[:] = imgs
            imgs = out
        return BTF(imgs, lights, views, {"source": "synthetic", "recipe": name})
    return synthesize


@pytest.fixture
def synthetic(tmp_path, monkeypatch):
    """resolve_material of a recipe with the tracer replaced by a seeded random BTF."""
    calls = []
    monkeypatch.setattr(synth, "synthesize", fake_synthesize(calls))
    mcfg = MaterialsConfig(size=4, per_ring=1, supersample=1)
    cache = tmp_path / "cache"

    def get():
        return resolve.resolve_material("impalla", mcfg, cache)
    return get, calls, cache


def test_a_changed_synthetic_cache_is_synthesised_again_and_says_so(synthetic, caplog):
    get, calls, cache = synthetic
    first = get()
    want, images = btf_mod.stored_hash(first), np.array(first.images)
    (folder,) = (cache / "materials").iterdir()
    overwrite_in_place(folder, images[:, ::-1].copy())
    caplog.set_level(logging.INFO)
    again = get()
    assert calls == ["impalla", "impalla"]
    assert "cannot be used, synthesising it again" in caplog.text and "content" in caplog.text
    assert btf_mod.stored_hash(again) == want == again.content_hash()
    assert np.array_equal(again.images, images)


def test_statistics_and_indices_are_those_of_the_data_that_is_there(tmp_config, tmp_path, small_btf):
    """The issue's case: σ and k cached for the old data, paired with renders of the new.
    A cache edited in place (its meta.json still claiming the old hash) is refused before
    any cached number is looked up; one saved anew gets numbers of its own."""
    from stimuli.config import load_config
    from stimuli.pipeline import statistics_of
    from stimuli.reduction.quantize import quantize_btf
    from stimuli.reduction.statistics import btf_statistics

    cfg = load_config(tmp_config)
    p = small_btf.save(tmp_path / "user.btf")
    before, _ = statistics_of(cfg, "user", btf_mod.load(p), progress=False)
    quantize_btf(btf_mod.load(p), [3.0], 0.8, tmp_path / "cache")
    newer = (small_btf.images * np.linspace(0.2, 1.0, small_btf.ni)[None, :, None, None, None]
             ).astype(np.float32)
    overwrite_in_place(p, newer)
    with pytest.raises(BTFError, match="content"):
        statistics_of(cfg, "user", btf_mod.load(p), progress=False)
    with pytest.raises(BTFError, match="content"):
        quantize_btf(btf_mod.load(p), [3.0], 0.8, tmp_path / "cache")
    BTF(newer, small_btf.lights, small_btf.views, {"source": "test"}).save(p)
    after, _ = statistics_of(cfg, "user", btf_mod.load(p), progress=False)
    want = btf_statistics(newer, chunk_images=cfg.statistics.chunk_images, progress=False)
    assert after.sigma1 == pytest.approx(want.sigma1) and after.sigma1 != pytest.approx(before.sigma1)


def test_render_stage_refuses_a_material_that_changed_during_the_build(tmp_config, tmp_path, small_btf):
    from stimuli.config import load_config
    from stimuli.pipeline import load_entry
    from stimuli.render.pipeline import MaterialEntry

    cfg = load_config(tmp_config)
    p = small_btf.save(tmp_path / "user.btf")
    entry = MaterialEntry("user", str(p), "0" * 32, (1, 1, 1), np.array([3.0]),
                          np.zeros((1, small_btf.n_images), int), np.array([1]), small_btf.n_images, "",
                          np.array([0.0]))
    with pytest.raises(BTFError, match="changed during the build"):
        load_entry(cfg, entry, tmp_path / "cache")
    entry.btf_hash = small_btf.content_hash()
    assert load_entry(cfg, entry, tmp_path / "cache").n_images == small_btf.n_images


# --- a user's real data, saved as a .btf cache, is re-imported, never replaced
LIGHTS, VIEWS = ring_subset(ubo81(), 1), ring_subset(ubo81(), 1)


def make_ubo(root: Path) -> None:
    rng = np.random.default_rng(3)
    n = 0
    for v in range(len(VIEWS)):
        for i in range(len(LIGHTS)):
            tl, pl, tv, pv = (int(round(float(x))) for x in
                              (LIGHTS.theta[i], LIGHTS.phi[i], VIEWS.theta[v], VIEWS.phi[v]))
            name = root / f"tv{tv:03d}_pv{pv:03d}" / f"{n:05d} tl{tl:03d} pl{pl:03d} tv{tv:03d} pv{pv:03d}.jpg"
            name.parent.mkdir(parents=True, exist_ok=True)
            buf = io.BytesIO()
            Image.fromarray(rng.integers(0, 256, (4, 4, 3), dtype=np.uint8)).save(buf, "JPEG", quality=95)
            name.write_bytes(buf.getvalue())
            n += 1


def test_a_database_is_imported_once_into_the_cache_and_again_when_it_changes(tmp_path, caplog):
    from stimuli.materials.readers import read_btf

    src = tmp_path / "wool"
    make_ubo(src)
    caplog.set_level(logging.INFO)
    got = resolve.import_database(src, MaterialsConfig(), tmp_path / "cache", LIGHTS, VIEWS)
    assert "imported 36 images (float16)" in caplog.text
    assert isinstance(got.images, np.memmap) and got.images.dtype == np.float16
    assert np.array_equal(got.images, read_btf(src, LIGHTS, VIEWS).images.astype(np.float16))
    caplog.clear()
    again = resolve.import_database(src, MaterialsConfig(), tmp_path / "cache", LIGHTS, VIEWS)
    assert "loading imported cache" in caplog.text and "imported 36" not in caplog.text
    assert btf_mod.stored_hash(again) == btf_mod.stored_hash(got)
    # an edited source file is a new import
    f = next(p for p in src.rglob("*.jpg"))
    f.write_bytes(f.read_bytes() + b"\0")
    caplog.clear()
    resolve.import_database(src, MaterialsConfig(), tmp_path / "cache", LIGHTS, VIEWS)
    assert "imported 36 images" in caplog.text
    assert len(list((tmp_path / "cache" / "materials" / "imported").iterdir())) == 2


def test_a_changed_user_cache_is_read_again_from_its_source_and_left_alone(tmp_path, caplog):
    from stimuli.materials.readers import read_btf

    src = tmp_path / "wool"
    make_ubo(src)
    real = read_btf(src, LIGHTS, VIEWS)
    p = real.save(tmp_path / "wool.btf")
    overwrite_in_place(p, np.zeros_like(real.images))
    edited = (p / "images.npy").read_bytes()
    caplog.set_level(logging.WARNING)
    got = resolve.resolve_material(str(p), MaterialsConfig(), tmp_path / "cache")
    assert "reading the material again from" in caplog.text and str(src) in caplog.text
    assert np.array_equal(got.images, real.images) and got.lights == LIGHTS
    assert btf_mod.stored_hash(got) == real.content_hash()
    assert (p / "images.npy").read_bytes() == edited          # the user's folder is untouched
    # without the source there is nothing to read again: a clear error, still nothing replaced
    (tmp_path / "wool").rename(tmp_path / "elsewhere")
    with pytest.raises(BTFError, match=r"wool\.btf/images\.npy: content"):
        resolve.resolve_material(str(p), MaterialsConfig(), tmp_path / "cache")
    assert (p / "images.npy").read_bytes() == edited


# --------------------------------------------------------------------------- item 8: the schema
def _meta(p):
    return json.loads((p / "meta.json").read_text())


def _set_meta(p, meta):
    (p / "meta.json").write_text(json.dumps(meta))


def _drop(key):
    def f(p):
        m = _meta(p)
        del m[key]
        _set_meta(p, m)
    return f


def _put(key, value):
    def f(p):
        m = _meta(p)
        m[key] = value
        _set_meta(p, m)
    return f


def _views(edit):
    def f(p):
        m = _meta(p)
        edit(m["views"])
        _set_meta(p, m)
    return f


def _images(arr_of):
    def f(p):
        a = np.load(p / "images.npy")
        np.save(p / "images.npy", arr_of(a))
    return f


def _truncate(p):
    f = p / "images.npy"
    os.truncate(f, f.stat().st_size // 2)


DAMAGE = {
    "meta missing a key": (_drop("views"), r"meta\.json: views: missing"),
    "meta not an object": (lambda p: (p / "meta.json").write_text("[1, 2]"), r"meta\.json: expected a JSON object"),
    "meta not JSON": (lambda p: (p / "meta.json").write_text("{"), r"meta\.json: unreadable"),
    "format of the wrong type": (_put("format", "1"), r"meta\.json: format: expected a JSON integer"),
    "format of another version": (_put("format", 2), r"meta\.json: format: 2, expected 1"),
    "hash of the wrong type": (_put("content_hash", 7), r"meta\.json: content_hash: expected a JSON string"),
    "hash not hex": (_put("content_hash", "x" * 32), r"meta\.json: content_hash: .* not 32 hex"),
    "provenance not an object": (_put("provenance", []), r"meta\.json: provenance: expected a JSON object"),
    "a direction not a number": (_views(lambda v: v["phi"].__setitem__(0, "north")), r"meta\.json: views\.phi"),
    "theta out of range": (_views(lambda v: v["theta"].__setitem__(0, 120)), r"meta\.json: views: theta"),
    "one direction dropped": (_views(lambda v: (v["theta"].pop(), v["phi"].pop())),
                              r"images\.npy: shape: \(6, 11, 5, 4, 3\), expected .*\(5, 11, H, W, 3\)"),
    "a direction twice": (_views(lambda v: (v["theta"].__setitem__(2, v["theta"][1]),
                                            v["phi"].__setitem__(2, v["phi"][1]))),
                          r"meta\.json: views: entries 1 and 2 are the same direction"),
    "images of another shape": (_images(lambda a: a[:, :10]), r"images\.npy: shape: \(6, 10, 5, 4, 3\)"),
    "images of another dtype": (_images(lambda a: a.astype(np.float64)), r"images\.npy: dtype: float64"),
    "images truncated": (_truncate, r"images\.npy: unreadable"),
    "images missing": (lambda p: (p / "images.npy").unlink(), r"images\.npy: missing"),
}


@pytest.mark.parametrize("damage", list(DAMAGE), ids=list(DAMAGE))
def test_a_damaged_cache_is_one_clear_error_naming_file_and_field(tmp_path, small_btf, damage, tmp_config,
                                                                  capsys):
    edit, message = DAMAGE[damage]
    p = small_btf.save(tmp_path / "mat")
    edit(p)
    with pytest.raises(BTFError, match=message):
        btf_mod.load(p)
    # through a command: one line, exit 2, no traceback; the user's folder is not replaced
    listing = sorted((f.name, f.stat().st_mtime_ns) for f in p.iterdir())
    assert cli.main(["stats", str(p), "--config", str(tmp_config)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and str(p) in err
    assert sorted((f.name, f.stat().st_mtime_ns) for f in p.iterdir()) == listing


@pytest.mark.parametrize("damage", ["meta missing a key", "one direction dropped", "images truncated",
                                    "images missing"])
def test_a_damaged_synthetic_cache_is_made_again_and_says_why(synthetic, caplog, damage):
    get, calls, cache = synthetic
    want = btf_mod.stored_hash(get())
    (folder,) = (cache / "materials").iterdir()
    DAMAGE[damage][0](folder)
    caplog.set_level(logging.WARNING)
    again = get()
    assert calls == ["impalla", "impalla"] and btf_mod.stored_hash(again) == want
    assert "synthesising it again" in caplog.text and str(folder) in caplog.text


# --------------------------------------------------------------------------- item 9: leftovers
def spawn(code: str) -> subprocess.Popen:
    """A second Python process running ``code`` with this checkout's packages; returns
    once it printed its first line (it is then where the test wants it)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env)
    ready, _, _ = select.select([proc.stdout], [], [], 60)
    line = proc.stdout.readline() if ready else ""
    if line.strip() != "ready":
        proc.kill()
        raise AssertionError(f"helper process did not start: {line!r} {proc.stderr.read()[-2000:]}")
    return proc


def kill(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGKILL)
    proc.wait(30)                              # reaped: its pid is no longer alive


#: A build killed half-way: an atomic write and a BTF cache, each stopped before its rename.
KILLED_BUILD = """
import os, sys, time
import numpy as np
from stimuli.files import atomic_path, build_lock
from stimuli.materials.btf import BTF
from stimuli.materials.directions import ring_subset, ubo81
folder = sys.argv[1] if len(sys.argv) > 1 else {folder!r}
with build_lock(folder):
    with atomic_path(os.path.join(folder, "stimuli", "full.png")) as tmp:
        open(tmp, "wb").write(b"x" * 300_000)
        d = ring_subset(ubo81(), 1)
        os.replace = lambda *a: (print("ready", flush=True), time.sleep(600))
        BTF(np.zeros((6, 6, 32, 32, 3), np.float32), d, d).save(os.path.join(folder, "materials", "m.btf"))
"""

#: A build that runs: it holds the lock, and has a temporary file open.
RUNNING_BUILD = """
import os, time
from stimuli.files import atomic_path, build_lock
with build_lock({folder!r}, clean=False):
    with atomic_path(os.path.join({folder!r}, "running.json")) as tmp:
        open(tmp, "w").write("half")
        print("ready", flush=True)
        time.sleep(600)
"""


def leftovers(folder: Path) -> set[str]:
    """Temporary names under ``folder`` (not those inside a temporary folder)."""
    return {p.name for p in folder.rglob(".*.tmp-*")
            if not any(".tmp-" in q.name for q in p.relative_to(folder).parents)}


def test_a_killed_builds_temporary_files_carry_its_host_and_pid(tmp_path):
    folder = tmp_path / "cache"
    folder.mkdir()
    proc = spawn(KILLED_BUILD.format(folder=str(folder)))
    kill(proc)
    names = leftovers(folder)
    assert len(names) == 2                      # .full.png.tmp-… and .m.btf.tmp-…
    owners = {files.parse_temp_name(n) for n in names}
    assert {(o.host, o.pid) for o in owners} == {(files.this_host(), proc.pid)}
    assert {o.target for o in owners} == {"full.png", "m.btf"}
    assert any(n.endswith(".png") for n in names)   # the writer's format still shows


def test_leftovers_of_killed_builds_go_those_of_running_builds_stay(tmp_path, caplog):
    folder = tmp_path / "cache"
    folder.mkdir()
    kill(spawn(KILLED_BUILD.format(folder=str(folder))))
    killed = leftovers(folder)
    # leftovers whose owner cannot be seen from here: another host's, and an old unowned name
    foreign = folder / "stimuli" / f".eps03.png{files.TEMP_MARK}otherhost-{os.getpid()}-0123abcd.png"
    foreign.write_bytes(b"y" * 1000)
    unowned = folder / ".k.csv.tmp-89abcdef.csv"
    unowned.write_bytes(b"z" * 10)
    running = spawn(RUNNING_BUILD.format(folder=str(folder)))
    try:
        live = leftovers(folder) - killed - {foreign.name, unowned.name}
        assert len(live) == 1
        caplog.set_level(logging.INFO)
        with files.build_lock(folder) as (report,):
            # another build holds the lock: only dead processes of this host are decided
            assert {p.name for p in report.removed} == killed
            assert report.freed > 300_000 + 6 * 6 * 32 * 32 * 3 * 4
            assert report.kept == 3
        assert leftovers(folder) == live | {foreign.name, unowned.name}
        assert re.search(r"removed 2 temporary files of killed builds, \d+\.\d kB freed", caplog.text)
    finally:
        kill(running)
    # no build holds the lock any more: everything left over goes, the other host's too
    caplog.clear()
    with files.build_lock(folder) as (report,):
        assert report.kept == 0 and len(report.removed) == 3
    assert leftovers(folder) == set()
    assert "removed 3 temporary files" in caplog.text
    assert (folder / files.LOCK_NAME).is_file()


def test_a_folder_locked_on_its_own_keeps_its_temporary_files(tmp_path):
    """A writer that locks only its part of the tree (a sub-folder's lock) is seen too."""
    folder = tmp_path / "cache"
    sub = folder / "difference"
    sub.mkdir(parents=True)
    other = sub / f".ab.json{files.TEMP_MARK}otherhost-1-0123abcd.json"
    other.write_text("{}")
    holder = spawn(RUNNING_BUILD.format(folder=str(sub)))
    try:
        with files.build_lock(folder) as (report,):
            assert report.removed == [] and report.kept == 2
        assert other.exists()
    finally:
        kill(holder)
    with files.build_lock(folder) as (report,):
        assert len(report.removed) == 2


def test_commands_clean_the_leftovers_of_killed_builds(tmp_path, tmp_config, small_btf, caplog):
    p = small_btf.save(tmp_path / "mat.btf")
    cache, out = tmp_config.parent.parent / "cache", tmp_config.parent.parent / "out"
    (cache / "materials").mkdir(parents=True)
    (out / "stimuli").mkdir(parents=True)
    dead = cache / "materials" / f".x.btf{files.TEMP_MARK}otherhost-1-0123abcd"
    dead.mkdir()
    (dead / "images.npy").write_bytes(b"0" * 2_000_000)
    (out / "stimuli" / ".full.png.tmp-0123abcd.png").write_bytes(b"0" * 500_000)
    caplog.set_level(logging.INFO)
    assert cli.main(["stats", str(p), "--config", str(tmp_config)]) == 0
    assert leftovers(cache) == leftovers(out) == set()
    assert "2.0 MB freed" in caplog.text and "500.0 kB freed" in caplog.text
