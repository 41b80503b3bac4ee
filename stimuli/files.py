"""Files on disk: atomic output, and the content hashes that cache keys and manifests use.

Atomic output writes to a temporary name beside the target, then renames: a crash
or Ctrl-C half-way leaves at most a hidden ``.NAME.tmp-*`` file, never a truncated
file under the final name that looks complete.

:func:`file_sha256` is the one SHA-256 of a file's bytes (the manifest's
``*_sha256`` columns, the session files' ``manifest_sha256``, the runner's image
check, the difference cache). :func:`source_hash` hashes the source of named
modules for cache keys: it finds them by module name, so a cache key follows a
module that moves instead of failing on a stale path.
"""
from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import io
import os
import uuid
from pathlib import Path


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path; on success it is fsynced and renamed to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{uuid.uuid4().hex[:8]}{path.suffix}")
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
