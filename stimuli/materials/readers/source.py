"""What the database readers share: a folder or zip as named images, decoding, assembly.

Listing the files of a folder or zip, mapping file-name angles to direction
indices, checking the set is complete and unambiguous before anything is
decoded, and decoding in a thread pool straight into the output array.  The
readers of :mod:`stimuli.materials.readers.ubo2003` and
:mod:`stimuli.materials.readers.utia` are built from these parts;
:func:`stimuli.materials.readers.read_btf` dispatches to them.
"""
from __future__ import annotations

import io
import os
import re
import threading
import zipfile
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Callable, Iterator

import numpy as np

from stimuli.materials.btf import BTF, BTFError, CACHE_SUFFIX, CacheWriter, load
from stimuli.colour import srgb_to_linear
from stimuli.materials.directions import Directions, ubo81
from stimuli.progress import bar as progress_bar

#: What :func:`read_btf` recognises, for error messages.
LAYOUTS = (
    "UBO2003: a folder or .zip of 'tvTTT_pvPPP/NNNNN tlTTT plPPP tvTTT pvPPP.jpg'",
    "UTIA: a folder of per-view folders of 'tlTTT_plPPP_tvTTT_pvPPP.png' or '.exr'",
    "UBO2014: a file 'NAME_W400xH400_L151xV151.btf' starting '!DFMF08FC'",
    f"BTF cache: a folder 'NAME{CACHE_SUFFIX}/' holding meta.json and images.npy",
)

#: How many offending files or directions an error message lists before it
#: summarises the rest as a count.
MAX_LISTED = 8

# Files that tools drop beside images; never part of a database.
_JUNK_NAMES = {"thumbs.db", "desktop.ini"}

# sRGB code value -> linear, as lookup tables: indexing is several times
# faster than evaluating the transfer curve for each of 6561 images.
LUT8 = srgb_to_linear(np.arange(256) / 255.0).astype(np.float32)
_LUT16 = None


def lut16() -> np.ndarray:
    """The 16-bit sRGB → linear table (built on first use; 256 KiB)."""
    global _LUT16
    if _LUT16 is None:
        _LUT16 = srgb_to_linear(np.arange(65536) / 65535.0).astype(np.float32)
    return _LUT16


# --- sources: a folder or a zip, seen as relative POSIX names ---------------

class Source:
    """Files of a folder or a zip archive, named by relative POSIX paths."""

    path: Path

    def names(self) -> Iterator[str]:
        raise NotImplementedError

    def read(self, name: str) -> bytes:
        raise NotImplementedError

    def display(self, name: str) -> str:
        """The name as an error message should show it."""
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class FolderSource(Source):
    def __init__(self, path):
        self.path = Path(path)

    def names(self):
        for dirpath, dirnames, filenames in os.walk(self.path):
            dirnames[:] = sorted(d for d in dirnames if not _is_junk(d))
            rel = PurePosixPath(Path(dirpath).relative_to(self.path).as_posix())
            for f in sorted(filenames):
                if not _is_junk(f):
                    yield str(rel / f) if str(rel) != "." else f

    def read(self, name):
        return (self.path / name).read_bytes()

    def display(self, name):
        return str(self.path / name)


class ZipSource(Source):
    """A zip archive; each worker thread gets its own handle.

    ``ZipFile`` shares one file position between readers, so separate handles
    keep concurrent reads from depending on its internal locking.
    """

    def __init__(self, path):
        self.path = Path(path)
        try:
            with zipfile.ZipFile(self.path) as zf:
                self._names = [n for n in zf.namelist()
                               if not n.endswith("/")
                               and not any(_is_junk(p) for p in n.split("/"))]
        except (zipfile.BadZipFile, OSError) as e:
            raise BTFError(f"{self.path}: not a readable zip archive ({e})") from None
        self._local = threading.local()
        self._handles: list[zipfile.ZipFile] = []
        self._lock = threading.Lock()

    def names(self):
        return iter(self._names)

    def read(self, name):
        zf = getattr(self._local, "zf", None)
        if zf is None:
            zf = zipfile.ZipFile(self.path)
            self._local.zf = zf
            with self._lock:
                self._handles.append(zf)
        return zf.read(name)

    def display(self, name):
        return f"{self.path}/{name}"

    def close(self):
        with self._lock:
            for zf in self._handles:
                zf.close()
            self._handles.clear()


def _is_junk(part: str) -> bool:
    return part.startswith(".") or part == "__MACOSX" or part.lower() in _JUNK_NAMES


def open_source(path) -> Source:
    """A :class:`Source` for a folder or a zip file; ``BTFError`` otherwise."""
    path = Path(path)
    if path.is_dir():
        return FolderSource(path)
    if path.is_file():
        if zipfile.is_zipfile(path):
            return ZipSource(path)
        raise BTFError(f"{path}: a file that is not a zip archive; expected one of:\n  "
                       + "\n  ".join(LAYOUTS))
    raise BTFError(f"{path}: no such file or folder")


# --- decoding ----------------------------------------------------------------

def decode_pillow_srgb(data: bytes, formats=None) -> np.ndarray:
    """8-bit sRGB image bytes → linear float32 ``(H, W, 3)`` in [0, 1].

    Grey images are replicated to RGB and alpha is dropped: a BTF image is
    opaque reflectance.
    """
    from PIL import Image

    with Image.open(io.BytesIO(data), formats=formats) as im:
        im.load()  # decode fully here, so a truncated file fails now
        rgb = im if im.mode == "RGB" else im.convert("RGB")
        arr = np.asarray(rgb)
    return np.take(LUT8, arr)


# --- assembling a BTF from named images --------------------------------------

def fmt_angles(a) -> str:
    """``(θi, φi, θv, φv) = (…)`` for messages, in degrees."""
    return "(θi, φi, θv, φv) = (" + ", ".join(f"{float(x):g}" for x in a) + ")"


#: A per-view folder name ``tvTTT_pvPPP``, shared by both database layouts.
VIEW_FOLDER = re.compile(r"^tv(\d+)_pv(\d+)$", re.IGNORECASE)


def check_view_folder(folder: str, tv: float, pv: float) -> None:
    """Raise if a file named for view (tv, pv) sits in a ``tvTTT_pvPPP`` folder of another
    view: a copied file in the wrong folder would otherwise silently take its name's place.
    Folders that do not follow the pattern, and the pole (any φ), are not checked."""
    f = VIEW_FOLDER.match(folder)
    if not f:
        return
    ftv, fpv = (float(g) for g in f.groups())
    if (ftv, fpv) != (tv, pv) and not (ftv == tv == 0.0):
        raise ValueError(f"its view (tv{tv:03.0f} pv{pv:03.0f}) is not its folder's ({folder})")


def _listing(items: list[str], what: str) -> str:
    head = "\n    ".join(items[:MAX_LISTED])
    more = f"\n    ... and {len(items) - MAX_LISTED} more" if len(items) > MAX_LISTED else ""
    return f"  {len(items)} {what}:\n    {head}{more}"


@dataclass(frozen=True)
class _Item:
    name: str
    angles: tuple
    i: int
    v: int


def assemble(source: Source, *, reader: str, parse: Callable[[str], "tuple | None"],
             decode: Callable[[bytes], np.ndarray], lights: Directions | None,
             views: Directions | None, ignore_extra: bool = False, workers: int | None = None,
             dtype=np.float32, cache=None, native_dtype: Callable[[bytes], type] | None = None,
             provenance: Callable[[], dict] | None = None) -> BTF:
    """Read every image of ``source`` into one BTF, in memory or straight into a cache.

    Parameters
    ----------
    source : Source
        The folder or zip.
    reader : str
        Reader name, for provenance and messages.
    parse : callable
        ``name -> (θi, φi, θv, φv)`` for an image file, ``None`` for a file
        that is not part of the layout (ignored); raises ``ValueError`` with
        a reason for an image whose name does not parse.
    decode : callable
        ``bytes -> (H, W, 3)`` linear float array; any exception is reported
        as an undecodable file.
    lights, views : Directions or None
        Direction sets; ``None`` means :func:`stimuli.materials.directions.ubo81`.
    ignore_extra : bool
        Skip images whose directions are not in the sets (read a subset of a
        database) instead of failing.
    workers : int or None
        Decoding threads (``None``: ThreadPoolExecutor's default).
    dtype : numpy dtype or "auto"
        float32 (default) or float16, to halve the memory of a full database;
        ``"auto"``: ``native_dtype(first file's bytes)``, the reader's choice for its
        source (float16 for 8-bit images, which it holds to within 2⁻¹¹ ≈ 4.9e-4 relative).
    cache : path, optional
        A ``NAME.btf`` folder to write: each decoded image goes straight into its
        memory-mapped ``images.npy`` (:class:`stimuli.materials.btf.CacheWriter`), so
        the memory held is a few images per decoding thread whatever the database's
        size, and the cache is returned loaded (memory-mapped, its hash verified).
        Without it the images are assembled in memory.
    native_dtype : callable, optional
        ``bytes -> float16 | float32`` for ``dtype="auto"``.
    provenance : callable, optional
        ``() -> dict`` of entries to add to the provenance once every image is read
        (a reader's own findings, e.g. how its EXR colours were read).

    Raises
    ------
    BTFError
        Naming every unparsable, out-of-set, duplicated or missing image
        before any is decoded, or the first undecodable or odd-sized one.
    """
    lights = ubo81() if lights is None else lights
    views = ubo81() if views is None else views
    ni, nv = len(lights), len(views)
    where = str(source.path)

    # Validate every name before decoding anything: a database with a hole
    # should fail in a second, not after minutes of JPEG decoding.
    bad_names, outside, duplicates = [], [], []
    slot: dict[tuple[int, int], _Item] = {}
    light_of: dict[tuple, int | None] = {}
    view_of: dict[tuple, int | None] = {}

    def lookup(dirs, memo, theta, phi):
        key = (theta, phi)
        if key not in memo:
            try:
                memo[key] = dirs.index_of(theta, phi)
            except (KeyError, ValueError):
                memo[key] = None
        return memo[key]

    for name in source.names():
        try:
            angles = parse(name)
        except ValueError as e:
            bad_names.append(f"{source.display(name)}: {e}")
            continue
        if angles is None:
            continue
        i = lookup(lights, light_of, angles[0], angles[1])
        v = lookup(views, view_of, angles[2], angles[3])
        if i is None or v is None:
            if not ignore_extra:
                which = " and ".join(w for w, k in (("light", i), ("view", v)) if k is None)
                outside.append(f"{source.display(name)}: {fmt_angles(angles)} "
                               f"({which} not in the direction set)")
            continue
        item = _Item(name, tuple(angles), i, v)
        if (v, i) in slot:
            duplicates.append(f"{fmt_angles(angles)}: {source.display(slot[(v, i)].name)} "
                              f"and {source.display(name)}")
        else:
            slot[(v, i)] = item

    missing = [fmt_angles((lights.theta[i], lights.phi[i], views.theta[v], views.phi[v]))
               for v in range(nv) for i in range(ni) if (v, i) not in slot]
    problems = []
    if bad_names:
        problems.append(_listing(bad_names, "file names that do not parse"))
    if outside:
        problems.append(_listing(outside, "images outside the direction sets "
                                          "(pass lights=/views=, or ignore_extra=True)"))
    if duplicates:
        problems.append(_listing(duplicates, "directions with more than one image"))
    if missing:
        problems.append(_listing(missing, f"missing images of {ni * nv}"))
    if problems:
        raise BTFError(f"{where}: not a complete {reader} BTF for {ni} lights x {nv} views\n"
                       + "\n".join(problems))

    order = [slot[(v, i)] for v in range(nv) for i in range(ni)]

    def load_one(item: _Item) -> np.ndarray:
        label = f"{source.display(item.name)} {fmt_angles(item.angles)}"
        try:
            data = source.read(item.name)
        except OSError as e:
            raise BTFError(f"{label}: cannot read ({e})") from None
        try:
            arr = decode(data)
        except BTFError as e:
            raise BTFError(f"{label}: {e}") from None
        except Exception as e:  # any decoder failure means a corrupt file
            raise BTFError(f"{label}: cannot decode image ({type(e).__name__}: {e})") from None
        if arr.ndim != 3 or arr.shape[2] != 3:
            raise BTFError(f"{label}: decoded to shape {arr.shape}, expected (H, W, 3)")
        return arr

    # The first image fixes the size every other one must have.
    first = load_one(order[0])
    H, W = first.shape[:2]
    if isinstance(dtype, str):
        if dtype != "auto" or native_dtype is None:
            raise ValueError(f"dtype must be float32, float16 or 'auto' (with native_dtype), got {dtype!r}")
        dtype = native_dtype(source.read(order[0].name))
    shape = (nv, ni, H, W, 3)
    writer = CacheWriter(cache, shape, dtype) if cache is not None else None
    try:
        images = writer.images if writer is not None else np.empty(shape, dtype=dtype)
        images[0, 0] = first
    except BaseException:
        if writer is not None:
            writer.__exit__(None, None, None)
        raise
    del first

    def fill(item: _Item) -> None:
        arr = load_one(item)
        if arr.shape[:2] != (H, W):
            raise BTFError(f"{source.display(item.name)} {fmt_angles(item.angles)}: "
                           f"{arr.shape[1]}x{arr.shape[0]} pixels (W x H), but "
                           f"{source.display(order[0].name)} is {W}x{H}")
        images[item.v, item.i] = arr  # written in place: no decoded image outlives its task

    rest = order[1:]
    try:
        with progress_bar(total=len(order), initial=1, desc=f"{reader} {source.path.name}", unit="img") as bar:
            pool = ThreadPoolExecutor(max_workers=workers)
            try:
                futures = [pool.submit(fill, item) for item in rest]
                for fut in as_completed(futures):
                    fut.result()
                    bar.update()
            except BaseException:
                pool.shutdown(wait=True, cancel_futures=True)
                raise
            pool.shutdown(wait=True)
        prov = {"reader": reader, "path": where, **(provenance() if provenance is not None else {})}
        if writer is None:
            return BTF(images, lights, views, prov)
        del images
        return load(writer.finish(lights, views, prov))
    finally:
        if writer is not None:
            writer.__exit__(None, None, None)   # removes the temporary folder unless finished
