"""Files on disk: atomic output, its leftovers, and the content hashes that cache keys and manifests use.

Atomic output writes to a temporary name beside the target, then renames: a crash
or Ctrl-C half-way leaves at most a hidden ``.NAME.tmp-HOST-PID-TOKEN`` file (or
folder), never a truncated file under the final name that looks complete.  Every
temporary name comes from :func:`temp_path`, so it says which process on which
host owns it; a build holds :func:`build_lock` on each folder it writes under, and
takes that moment to remove the leftovers of killed builds (:func:`clean_leftovers`,
rules in ``docs/architecture.md``, "Caches").

:func:`hash_unless_unchanged` re-hashes a file only when its stat fingerprint
(:func:`stat_fingerprint`) differs from the one a small on-disk
:class:`HashRecord` remembers from the last time it was hashed; :func:`keyed_output`
uses the same record to skip writing an output (a figure, a table) whose inputs' key and
file are unchanged.

:func:`file_sha256` is the one SHA-256 of a file's bytes (the manifest's
``*_sha256`` columns, the session files' ``manifest_sha256``, the runner's image
check, the difference cache). :func:`source_hash` hashes the source of named
modules for cache keys: it finds them by module name, so a cache key follows a
module that moves instead of failing on a stale path.
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import importlib.util
import io
import json
import logging
import os
import re
import shutil
import socket
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

log = logging.getLogger("stimuli.files")

#: What marks a temporary name: ``.NAME`` + this + ``HOST-PID-TOKEN`` (+ the target's suffix).
TEMP_MARK = ".tmp-"

# A temporary name as temp_path writes it, or (no host, no pid) as writers did before
# ownership was recorded; the target keeps its suffix at the end so that tools that
# pick a format by extension (PIL) still do.
_TEMP_NAME = re.compile(r"^\.(?P<target>.+)\.tmp-(?:(?P<host>[A-Za-z0-9._-]+)-(?P<pid>\d+)-)?"
                        r"(?P<token>[0-9a-f]{8})(?P<suffix>\.[^.]*)?$")


def this_host() -> str:
    """This host's name as temporary names carry it (letters, digits, ``.``, ``_``, ``-``)."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", socket.gethostname())[:40] or "localhost"


def temp_path(path, suffix: str | None = None) -> Path:
    """A fresh temporary name beside ``path``: ``.NAME.tmp-HOST-PID-TOKEN{suffix}``.

    The one source of temporary names of every atomic writer (files and folders), so
    that a leftover of a killed process can be told from the work of a running one
    (:func:`clean_leftovers`).  ``suffix`` defaults to the target's own.
    """
    path = Path(path)
    suffix = path.suffix if suffix is None else suffix
    return path.with_name(f".{path.name}{TEMP_MARK}{this_host()}-{os.getpid()}-"
                          f"{uuid.uuid4().hex[:8]}{suffix}")


@dataclass(frozen=True)
class TempName:
    """What a temporary name says about its owner (``host``/``pid`` None: written before
    names carried them, so the owner is unknown)."""

    target: str
    host: str | None
    pid: int | None


def parse_temp_name(name: str) -> TempName | None:
    """The owner a temporary name records, or None for a name that is not one."""
    m = _TEMP_NAME.match(name)
    if not m:
        return None
    pid = m.group("pid")
    return TempName(m.group("target"), m.group("host"), int(pid) if pid else None)


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists on this host (a zombie counts; a recycled pid
    looks alive, which only delays a removal)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:      # exists, owned by someone else
        return True
    return True


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path; on success it is fsynced and renamed to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_path(path)
    try:
        yield tmp
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write_text(path, text: str) -> Path:
    with atomic_path(path) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
    return Path(path)


def atomic_write_bytes(path, data: bytes) -> Path:
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data)
    return Path(path)


def file_sha256(path) -> str:
    """SHA-256 (hex) of a file's bytes, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


# --------------------------------------------------------------------------- stat fingerprints
def stat_fingerprint(path) -> list[int]:
    """``[size, mtime_ns, ctime_ns, inode]`` of a file: what changes when its bytes may have.

    An in-place rewrite changes the mtime, a replacement the inode, and a tool that
    sets the mtime back (``touch -r``, ``os.utime``) still changes the ctime, which
    nothing can set.  What it cannot see: a rewrite of the same size within one tick
    of the filesystem's clock after the file was hashed.
    """
    st = os.stat(path)
    return [st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino]


class HashRecord:
    """The hashes of some files and the stat fingerprints they had when hashed.

    A small JSON file (``{"format": 1, "entries": {KEY: {"files": {REL: fingerprint},
    "hash": H}}}``, paths relative to the record's folder) that lets a caller skip
    hashing files that have not changed (:func:`hash_unless_unchanged`).  A record
    that is missing, unreadable or of another format is empty: everything is hashed
    again, nothing is trusted.  :meth:`save` writes it atomically when it changed; a
    folder that cannot be written (read-only data) only costs a re-hash next time.
    """

    FORMAT = 1

    def __init__(self, path):
        self.path = Path(path)
        self.entries: dict = {}
        self.changed = False
        try:
            data = json.loads(self.path.read_text(encoding="utf-8"))
            if isinstance(data, dict) and data.get("format") == self.FORMAT \
                    and isinstance(data.get("entries"), dict):
                self.entries = data["entries"]
        except (OSError, ValueError):
            pass

    def _rel(self, f) -> str:
        return Path(os.path.relpath(f, self.path.parent)).as_posix()

    def fingerprints(self, files) -> dict | None:
        """``{relative path: fingerprint}`` of ``files`` now; None if one is missing."""
        try:
            return {self._rel(f): stat_fingerprint(f) for f in files}
        except OSError:
            return None

    def lookup(self, key: str, files) -> str | None:
        """The hash stored under ``key`` if every file's fingerprint is unchanged."""
        entry = self.entries.get(key)
        if not isinstance(entry, dict) or not isinstance(entry.get("hash"), str):
            return None
        now = self.fingerprints(files)
        return entry["hash"] if now is not None and entry.get("files") == now else None

    def store(self, key: str, fingerprints: dict, value: str) -> None:
        """Remember that files with these ``fingerprints`` hash to ``value``."""
        self.entries[key] = {"files": fingerprints, "hash": value}
        self.changed = True

    def remember(self, key: str, files, value: str) -> None:
        """Record ``value`` for ``files`` as they are now: for a writer that has just
        written them and hashed what it wrote."""
        fp = self.fingerprints(files)
        if fp is not None:
            self.store(key, fp, value)

    def save(self) -> bool:
        """Write the record if it changed; False if the folder cannot be written."""
        if not self.changed:
            return True
        try:
            atomic_write_text(self.path, json.dumps({"format": self.FORMAT, "entries": self.entries},
                                                    sort_keys=True))
        except OSError as e:
            log.debug("cannot write hash record %s (%s): files will be hashed again", self.path, e)
            return False
        self.changed = False
        return True


def hash_unless_unchanged(files, record, compute: Callable[[], str] | None = None,
                          key: str | None = None) -> tuple[str, bool]:
    """A hash of ``files``, computed only when one of their stat fingerprints changed.

    Parameters
    ----------
    files : path or sequence of paths
        What the hash depends on.
    record : HashRecord or path
        Where fingerprints and hashes are kept; a path is opened and saved here.
    compute : callable, optional
        ``() -> str``, the hash of the files as they are; default: :func:`file_sha256`
        of the one file.
    key : str, optional
        The entry's name in the record; default: the first file's path relative to
        the record.

    Returns
    -------
    (str, bool)
        The hash, and whether it was computed (False: taken from the record).
        A file that changes while it is hashed gives the new hash but is not recorded.
    """
    files = [Path(files)] if isinstance(files, (str, os.PathLike)) else [Path(f) for f in files]
    own = not isinstance(record, HashRecord)
    rec = HashRecord(record) if own else record
    key = key if key is not None else rec._rel(files[0])
    got = rec.lookup(key, files)
    if got is not None:
        return got, False
    before = rec.fingerprints(files)
    value = compute() if compute is not None else file_sha256(files[0])
    if before is not None and rec.fingerprints(files) == before:
        rec.store(key, before, value)
        if own:
            rec.save()
    return value, True


#: The :class:`HashRecord` of an output folder's keyed outputs (:func:`keyed_output`).
OUTPUT_RECORD = "outputs.json"


def output_record(folder) -> HashRecord:
    """The record of the keyed outputs under ``folder`` (``FOLDER/outputs.json``)."""
    return HashRecord(Path(folder) / OUTPUT_RECORD)


def keyed_output(path, key: str, record: HashRecord, write: Callable[[Path], object]) -> bool:
    """Write the output ``path`` only when it is not the one made from inputs ``key``.

    An output (a figure, a table, the contact sheet) is keyed like any cache entry: ``key``
    is a hash of everything it is made from (data, options, the drawing code's source).
    ``record`` (one :class:`HashRecord` for many outputs) keeps, per output, the key it was
    written for and the stat fingerprint it had then; the output is up to date when both
    still match, so an output that was deleted, edited or replaced is written again.

    Parameters
    ----------
    path : path
        The output file.
    key : str
        The hash of its inputs.
    record : HashRecord
        Where the keys are kept (saved by the caller, once for many outputs).
    write : callable
        ``write(path)`` writes it (atomically).

    Returns
    -------
    bool
        True if it was written, False if it was up to date (nothing read or drawn).
    """
    path = Path(path)
    entry = record._rel(path)
    if record.lookup(entry, [path]) == key:
        return False
    write(path)
    record.remember(entry, [path], key)
    return True


def inputs_key(*parts) -> str:
    """A short hash of ``parts`` (JSON-able values), for :func:`keyed_output`."""
    text = json.dumps(parts, sort_keys=True, default=str)
    return hashlib.blake2b(text.encode(), digest_size=12).hexdigest()


# --------------------------------------------------------------------------- builds and leftovers
#: The lock file a build holds in each folder it writes under.
LOCK_NAME = ".build.lock"


@dataclass
class Cleanup:
    """What :func:`clean_leftovers` did in one folder."""

    folder: Path
    removed: list
    freed: int            # bytes
    kept: int             # temporary names whose builds may still be running

    def describe(self) -> str:
        names = ", ".join(p.name for p in self.removed[:3]) + (" …" if len(self.removed) > 3 else "")
        return (f"{self.folder}: removed {len(self.removed)} temporary "
                f"{'file' if len(self.removed) == 1 else 'files'} of killed builds, "
                f"{format_bytes(self.freed)} freed ({names})")


def format_bytes(n: int) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000.0
    return f"{n:.1f} GB"


def _tree_size(path: Path) -> int:
    if not path.is_dir() or path.is_symlink():
        return path.lstat().st_size
    return sum(f.lstat().st_size for f in path.rglob("*") if not f.is_dir() or f.is_symlink())


def is_leftover(info: TempName, alone: bool) -> bool:
    """Whether the temporary file or folder ``info`` belongs to no running build.

    True when no build holds the lock of its folder (``alone``), or when its owner
    ran on this host and is no longer alive.  A name from another host (or with no
    owner) is decided by the lock alone: that host's processes cannot be seen from here.
    """
    if alone:
        return True
    return info.host == this_host() and info.pid is not None and not pid_alive(info.pid)


def lock_free(folder) -> bool:
    """Whether no process holds ``folder``'s build lock (True where there is no lock file)."""
    try:
        fd = os.open(Path(folder) / LOCK_NAME, os.O_RDWR)
    except FileNotFoundError:
        return True
    try:
        return _try_lock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    finally:
        os.close(fd)


def clean_leftovers(folder, alone: bool) -> Cleanup:
    """Remove, under ``folder``, the temporary names (:func:`temp_path`) of killed builds.

    ``alone``: no other build holds ``folder``'s lock (:func:`build_lock` decides it).
    A sub-folder with a lock file of its own (a writer that locks only its part of
    the tree) is alone only if that lock is free too.  A temporary folder is removed
    whole and not searched.  Which names go: :func:`is_leftover`.
    """
    folder = Path(folder)
    report = Cleanup(folder, [], 0, 0)
    free = {str(folder): alone}
    for dirpath, dirnames, filenames in os.walk(folder):
        here = free.get(dirpath, alone)
        if dirpath != str(folder) and here and LOCK_NAME in filenames:
            here = free[dirpath] = lock_free(dirpath)
        for names, is_dir in ((dirnames, True), (filenames, False)):
            for name in list(names):
                info = parse_temp_name(name)
                if info is None:
                    if is_dir:
                        free[os.path.join(dirpath, name)] = here
                    continue
                if is_dir:
                    names.remove(name)          # never search inside a temporary folder
                p = Path(dirpath) / name
                if not is_leftover(info, here):
                    report.kept += 1
                    continue
                try:
                    size = _tree_size(p)
                    if is_dir and not p.is_symlink():
                        shutil.rmtree(p)
                    else:
                        p.unlink()
                except FileNotFoundError:       # another build's cleanup was first
                    continue
                except OSError as e:            # not ours to remove (permissions): say so, go on
                    log.warning("%s: cannot remove leftover temporary name (%s)", p, e)
                    report.kept += 1
                    continue
                report.removed.append(p)
                report.freed += size
    return report


@contextlib.contextmanager
def build_lock(*folders, clean: bool = True):
    """Hold the build lock of each folder while the block runs; clean leftovers first.

    Every build holds a shared ``fcntl.flock`` on ``FOLDER/.build.lock`` of each folder
    it writes under (the cache and the output folder), so builds run side by side;
    the kernel (or the NFS server, which Linux's NFS client asks) releases it when
    the process dies, however it dies.  Before taking it, a build tries the lock
    exclusively without waiting: if it gets it, no build is running there, and every
    leftover temporary name is removed; otherwise only those of dead processes of
    this host (:func:`clean_leftovers`).  A filesystem without ``flock`` counts as
    never alone.  Yields the :class:`Cleanup` of each folder; each is logged.
    """
    reports, fds = [], []
    try:
        for folder in dict.fromkeys(Path(f).resolve() for f in folders):
            folder.mkdir(parents=True, exist_ok=True)
            fd = os.open(folder / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o666)
            fds.append(fd)
            alone = _try_lock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            if clean:
                report = clean_leftovers(folder, alone)
                reports.append(report)
                if report.removed:
                    log.warning("%s", report.describe())
                if report.kept:
                    log.info("%s: %d temporary files left alone: their builds may be running",
                             folder, report.kept)
            # shared from here on: waits only while another build cleans with the lock exclusive
            _try_lock(fd, fcntl.LOCK_SH)
        yield reports
    finally:
        for fd in fds:
            os.close(fd)                # releases the lock


def _try_lock(fd: int, how: int) -> bool:
    try:
        fcntl.flock(fd, how)
        return True
    except BlockingIOError:
        return False
    except OSError as e:
        if e.errno in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
            return False
        raise


def module_source(name: str) -> bytes:
    """The source bytes of the module (or package ``__init__``) importable as ``name``."""
    spec = importlib.util.find_spec(name)
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        raise ModuleNotFoundError(f"no Python source for module {name!r}")
    return Path(spec.origin).read_bytes()


def source_hash(*names: str, digest_size: int = 8) -> str:
    """BLAKE2b of the sources of the named modules, in the order given (for cache keys)."""
    h = hashlib.blake2b(digest_size=digest_size)
    for name in names:
        h.update(module_source(name))
    return h.hexdigest()


def npy_bytes(arr) -> bytes:
    """``arr`` as the bytes of a ``.npy`` file (for atomic writes of arrays)."""
    import numpy as np
    buf = io.BytesIO()
    np.save(buf, arr)
    return buf.getvalue()
