"""Content-addressed cache of LPCA / LPCA+ compressions (Filip et al. 2008, Section 9.1).

The LPCA of a 64×64-texel, 81×81-image BTF takes minutes (a 4096² Gram matrix
of 19 683-long rows and ~30 refit-and-reassign iterations), so a compression
is computed once per input and kept under ``CACHE/compress/KEY.npz``.  KEY
hashes everything that determines the model: the BTF's content hash, the
substitution index (LPCA+) or "full" (LPCA), r, c, the iteration cap, the
seed, the weight type, the source of :mod:`stimuli.compression.lpca` (editing the
algorithm recomputes) and :data:`CACHE_VERSION`, to be bumped when the data
matrix or the ΔE of :mod:`stimuli.compression.lpca_plus` change (that module also holds the
reports, whose edits should not cost minutes of recomputation).

The entry holds the model (labels, weights, means, eigenvectors) and what was
measured when it was computed: seconds, traced peak bytes and ΔE against the
full BTF (:func:`stimuli.compression.lpca_plus.delta_e`).  The storage accounting is redone
on load (:func:`stimuli.compression.lpca_plus.assemble`), so it always follows the current
code.  A cached result reports the measured numbers, flagged ``from_cache``.
"""
from __future__ import annotations

import hashlib
import io
import json
import logging
from pathlib import Path

import numpy as np

from stimuli.files import atomic_write_bytes, source_hash
from stimuli.materials.btf import BTF, stored_hash
from stimuli.compression.lpca_plus import CompressionResult, assemble, compress_btf, delta_e
from stimuli.compression.lpca import LPCAModel

log = logging.getLogger("stimuli.compress")

#: Bump when a cached entry's meaning changes in a way the source hash does not see.
CACHE_VERSION = 1


def _code_hash() -> str:
    return source_hash("stimuli.compression.lpca")


def compression_key(btf_hash: str, index, r: int, c: int, max_iter: int, seed: int, weight_dtype) -> str:
    """Hash of every input of one compression (``index`` None = LPCA of all images)."""
    idx = "full" if index is None else hashlib.sha256(
        np.ascontiguousarray(index, np.int32).tobytes()).hexdigest()
    blob = json.dumps({"btf": btf_hash, "index": idx, "r": int(r), "c": int(c), "max_iter": int(max_iter),
                       "seed": int(seed), "weights": np.dtype(weight_dtype).name, "code": _code_hash(),
                       "version": CACHE_VERSION, "what": "compress"}, sort_keys=True)
    return hashlib.blake2b(blob.encode(), digest_size=16).hexdigest()


def _save(path: Path, res: CompressionResult, de: dict) -> None:
    m = res.model
    meta = {"method": res.method, "shape": list(res.shape), "seconds": res.seconds,
            "peak_bytes": res.peak_bytes, "errors": list(map(float, m.errors)), "n_iter": m.n_iter,
            "converged": bool(m.converged), "path": m.path, "delta_e": de}
    buf = io.BytesIO()
    np.savez(buf, labels=m.labels, weights=m.weights, means=m.means, eigvecs=m.eigvecs,
             n_components=m.n_components, meta=np.array(json.dumps(meta)))
    atomic_write_bytes(path, buf.getvalue())


def _load(path: Path, btf: BTF, index):
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            model = LPCAModel(z["labels"], z["weights"], z["means"], z["eigvecs"], z["n_components"],
                              meta["errors"], meta["n_iter"], meta["converged"], meta["path"])
        if meta["method"] != ("LPCA" if index is None else "LPCA+"):
            raise ValueError(f"holds {meta['method']}")
        return assemble(btf, model, index, meta["seconds"], meta["peak_bytes"]), meta["delta_e"]
    except (OSError, ValueError, KeyError) as e:
        log.warning("ignoring unreadable compression cache %s (%s)", path, e)
        return None


def cached_compress(btf: BTF, index=None, r: int = 5, c: int = 10, max_iter: int = 50, seed: int = 0,
                    weight_dtype=np.float32, cache_dir=None):
    """:func:`stimuli.compression.lpca_plus.compress_btf` plus its ΔE, read from the cache when there.

    Returns
    -------
    (result, delta_e, from_cache) : CompressionResult, dict, bool
        ``delta_e`` is :func:`stimuli.compression.lpca_plus.delta_e` of the result (mean, p95, max).
    """
    key = compression_key(stored_hash(btf), index, r, c, max_iter, seed, weight_dtype)
    path = Path(cache_dir) / "compress" / f"{key}.npz" if cache_dir is not None else None
    if path is not None and path.is_file():
        got = _load(path, btf, index)
        if got is not None:
            log.info("compression cache hit %s", path)
            return got[0], got[1], True
    res = compress_btf(btf, r, c, index, max_iter, seed, weight_dtype)
    de = delta_e(btf, [res])[0]
    if path is not None:
        _save(path, res, de)
        log.info("%s: %.1f s, cached %s", res.method, res.seconds, path)
    return res, de, False


