"""Vector quantisation of BTF images (Filip et al. 2008, Section 5); ``stimuli quantize`` and
``stimuli make`` run it per material (:func:`stimuli.pipeline.quantize`, :func:`stimuli.pipeline.make`).

For each material: the L* stack, the similarity matrix A (skipping what the
substitution never reads, see :mod:`stimuli.reduction.similarity`), the substitution
index I for every requested ε (Table 2, one run over the same A; or, with
``method = "nested"``, the nested option of :mod:`stimuli.reduction.substitution`), k(ε),
the mean L* error of each reconstruction (:func:`stimuli.reduction.reconstruction.lstar_errors`)
and the figures.  A is not kept; the indices, k(ε) and the errors are cached under
``CACHE_DIR/quantize/KEY.npz``, KEY being a hash of the BTF's content hash, the
ε list, η, the method (when not Table 2) and :data:`CODE_VERSION`.  The outputs are
keyed too (:func:`stimuli.files.keyed_output`, ``OUT/outputs.json``): a second run with
the same inputs reads the cache and writes and draws nothing.

Outputs, all written atomically (temporary name, then rename), under
``OUT/quantize/``::

    MATERIAL/index_eps{ε}.npy   flat int32 index, m = v*ni + i, -1 = preserved
    MATERIAL/k.csv              material, eps, eta, k, n_images
    MATERIAL/map_eps{ε}.png     substitution map (rows illumination, columns view)
    MATERIAL/maps.png           all ε side by side (Figure 5, bottom row)
    MATERIAL/k_vs_eps.png       k against ε (Figure 4)
    k.csv, k_vs_eps.png         the same over all materials of the run
"""
from __future__ import annotations

import csv
import hashlib
import io
import json
import logging
import math
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stimuli.files import HashRecord, atomic_write_bytes as _atomic_bytes, inputs_key, keyed_output, npy_bytes, \
    output_record, source_hash
from stimuli.materials.btf import BTF, stored_hash
from stimuli.reduction.reconstruction import lstar_errors
from stimuli.reduction.similarity import lstar_stack, similarity_matrix
from stimuli.reduction.substitution import (check_index, check_nested, nested_indices, preserved_count,
                                            substitution_indices)
from stimuli.reduction import figures as qf

log = logging.getLogger("stimuli.quantize")

#: Bump when anything that changes the indices for the same inputs changes.
CODE_VERSION = 1
#: Above this many images the full (N×N) oracle check of each index is skipped;
#: the cheap invariants are always checked.
FULL_CHECK_MAX_IMAGES = 2500
#: The reductions: the paper's Table 2 (the default) and the nested option.
METHODS = ("table2", "nested")


@dataclass
class QuantizeResult:
    """Indices and k(ε) of one BTF.

    Attributes
    ----------
    eps : ndarray (n_eps,)
        The thresholds, sorted ascending, duplicates removed.
    eta : float
    indices : ndarray (n_eps, ni*nv), int32
        Row e is I for ``eps[e]``; flat ``m = v*ni + i``; -1 = preserved.
    k : ndarray (n_eps,), int64
        Preserved images per ε.
    ni, nv : int
    key : str
        Cache key.
    from_cache : bool
        True when read from the cache instead of computed.
    stats : dict
        Similarity statistics (pairs evaluated/skipped, seconds).
    lstar_error : ndarray (n_eps,)
        Mean L* error of the reconstruction at each ε (the realised difference).
    method : str
        ``"table2"`` or ``"nested"``.
    """

    eps: np.ndarray
    eta: float
    indices: np.ndarray
    k: np.ndarray
    ni: int
    nv: int
    key: str
    from_cache: bool = False
    stats: dict = field(default_factory=dict)
    lstar_error: np.ndarray = field(default_factory=lambda: np.zeros(0))
    method: str = "table2"

    def index_for(self, eps: float) -> np.ndarray:
        hit = np.flatnonzero(self.eps == float(eps))
        if not hit.size:
            raise KeyError(f"eps={eps:g} was not computed (have {', '.join(f'{e:g}' for e in self.eps)})")
        return self.indices[hit[0]]


def _normalise_eps(eps_list) -> np.ndarray:
    eps = np.unique(np.asarray(list(np.atleast_1d(eps_list)), dtype=np.float64))
    if eps.size == 0 or np.any(~np.isfinite(eps)) or np.any(eps < 0):
        raise ValueError(f"eps must be a non-empty list of finite numbers >= 0, got {list(eps_list)!r}")
    return eps


def cache_key(btf_hash: str, eps, eta: float, method: str = "table2", lstar: str = "float32") -> str:
    """Hash of everything that determines the indices (Table 2's keys are those of before
    the nested option and the float16 L* stack existed, so their caches stay valid)."""
    d = {"btf": btf_hash, "eps": [float(e) for e in eps], "eta": float(eta),
         "code": CODE_VERSION, "what": "quantize"}
    if method != "table2":
        d["method"] = method
    if lstar != "float32":
        d["lstar"] = lstar
    blob = json.dumps(d, sort_keys=True)
    return hashlib.blake2b(blob.encode(), digest_size=16).hexdigest()


def _load_cached(path: Path, eps, eta, ni, nv):
    try:
        with np.load(path, allow_pickle=False) as z:
            ok = (np.array_equal(z["eps"], eps) and float(z["eta"]) == float(eta)
                  and z["indices"].shape == (eps.size, ni * nv))
            if not ok:
                return None
            err = z["lstar_error"] if "lstar_error" in z.files else None
            return z["indices"].astype(np.int32), json.loads(str(z["stats"])), err
    except (OSError, ValueError, KeyError) as e:
        log.warning("ignoring unreadable quantize cache %s (%s)", path, e)
        return None


def _write_cache(cfile: Path, indices, eps, eta, k, stats, err) -> None:
    buf = io.BytesIO()
    np.savez(buf, indices=indices, eps=eps, eta=np.float64(eta), k=k,
             stats=np.array(json.dumps(stats)), lstar_error=np.asarray(err, np.float64))
    _atomic_bytes(cfile, buf.getvalue())


def quantize_btf(btf: BTF, eps_list, eta: float, cache_dir=None, method: str = "table2",
                 lstar: str = "float32", work_dir=None) -> QuantizeResult:
    """Substitution indices and k(ε) of a BTF for several ε (Section 5, Table 2).

    Parameters
    ----------
    btf : BTF
    eps_list : sequence of float
        Luminance thresholds ε (L*), ≥ 0.
    eta : float
        View-distance limit η of hemiDist.
    cache_dir : path, optional
        Cache root; ``None`` computes without caching.
    method : str
        ``"table2"`` (the paper's, default) or ``"nested"`` (preserved sets nested in ε).
    lstar : {"float32", "float16"}
        The L* stack: float32 in memory (default), or float16 memory-mapped in a
        temporary file under ``work_dir`` (default the system's temporary folder) and
        read in chunks, for a BTF whose float32 stack does not fit in memory (14.6 GB at
        400² × 151²); A is then within 0.0625 of the float32 result
        (:func:`stimuli.reduction.similarity.float16_margin`).

    Returns
    -------
    QuantizeResult
    """
    eps = _normalise_eps(eps_list)
    eta = float(eta)
    if not (eta >= 0) or math.isnan(eta):
        raise ValueError(f"eta must be a number >= 0, got {eta!r}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    ni, nv = btf.ni, btf.nv
    if lstar not in ("float32", "float16"):
        raise ValueError(f"lstar must be 'float32' or 'float16', got {lstar!r}")
    key = cache_key(stored_hash(btf), eps, eta, method, lstar)
    cfile = Path(cache_dir) / "quantize" / f"{key}.npz" if cache_dir is not None else None
    if cfile is not None and cfile.is_file():
        got = _load_cached(cfile, eps, eta, ni, nv)
        if got is not None:
            indices, stats, err = got
            k = (indices < 0).sum(axis=1).astype(np.int64)
            if err is None:       # a cache from before the errors were kept: add them
                err = lstar_errors(lstar_stack(btf), indices)
                _write_cache(cfile, indices, eps, eta, k, stats, err)
            log.info("cache hit %s", cfile)
            return QuantizeResult(eps, eta, indices, k, ni, nv, key, True, stats, err, method)
    if lstar == "float16":
        with tempfile.TemporaryDirectory(prefix="lstar-", dir=work_dir) as d:
            L = np.lib.format.open_memmap(Path(d) / "lstar.npy", mode="w+", dtype=np.float16,
                                          shape=(btf.n_images, int(np.prod(btf.shape_xy))))
            lstar_stack(btf, out=L)
            res = _compute(btf, L, eps, eta, method, key, cfile)
            del L
            return res
    return _compute(btf, lstar_stack(btf), eps, eta, method, key, cfile)


def _compute(btf, L, eps, eta, method, key, cfile) -> QuantizeResult:
    ni, nv = btf.ni, btf.nv
    t0 = time.perf_counter()
    sim = similarity_matrix(L, ni, nv, btf.views, eta=eta, eps_max=float(eps.max()), shape_xy=btf.shape_xy)
    assert sim.covers(eps, eta)
    full = btf.n_images <= FULL_CHECK_MAX_IMAGES
    if method == "nested":
        indices = nested_indices(sim.A, ni, nv, btf.views, eps, eta)
        check_nested(indices, sim.A, ni, nv, btf.views, eps, eta, full=full)
    else:
        indices = substitution_indices(sim.A, ni, nv, btf.views, eps, eta)
        for e, I in zip(eps, indices):
            check_index(I, sim.A, ni, nv, btf.views, e, eta, full=full)
    stats = dict(sim.stats, total_seconds=time.perf_counter() - t0)
    del sim
    err = lstar_errors(L, indices)
    del L
    k = np.array([preserved_count(I) for I in indices], dtype=np.int64)
    if cfile is not None:
        _write_cache(cfile, indices, eps, eta, k, stats, err)
        log.info("computed and cached %s in %.1f s", cfile, stats["total_seconds"])
    return QuantizeResult(eps, eta, indices, k, ni, nv, key, False, stats, err, method)


def _eps_tag(e: float) -> str:
    return f"{float(e):g}".replace(".", "p")


def k_rows(name: str, result: QuantizeResult) -> list[dict]:
    return [{"material": name, "eps": f"{e:g}", "eta": f"{result.eta:g}", "k": int(k),
             "n_images": result.ni * result.nv} for e, k in zip(result.eps, result.k)]


def _csv_bytes(rows: list[dict]) -> bytes:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=["material", "eps", "eta", "k", "n_images"], lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue().encode()


def figures_code_hash() -> str:
    """Hash of the source that draws the maps and k(ε) plots (their titles are made here)."""
    return source_hash("stimuli.reduction.figures", "stimuli.reduction.quantize")


def _write_keyed(record: HashRecord, what: str, outputs) -> None:
    """Write each ``(path, key, write)`` of ``outputs`` that is not up to date
    (:func:`stimuli.files.keyed_output`) and log how many were skipped."""
    written = sum(keyed_output(path, key, record, write) for path, key, write in outputs)
    record.save()
    if written < len(outputs):
        log.info("%s: %d of %d outputs up to date, not redrawn; %d written", what,
                 len(outputs) - written, len(outputs), written)
    else:
        log.info("%s: %d outputs written", what, written)


def write_outputs(name: str, result: QuantizeResult, out_dir, figures: bool = True,
                  record: HashRecord | None = None) -> Path:
    """Write one material's indices, k(ε) CSV and figures; returns its folder.

    Each output is keyed by what it is made of (the indices' cache key, the name, the
    drawing code) and skipped when up to date (``record``, default ``OUT/outputs.json``).
    """
    folder = Path(out_dir) / "quantize" / name
    record = record if record is not None else output_record(out_dir)
    outputs = []
    for e, I in zip(result.eps, result.indices):
        outputs.append((folder / f"index_eps{_eps_tag(e)}.npy", inputs_key("index", result.key, float(e)),
                        lambda p, I=I: _atomic_bytes(p, npy_bytes(I))))
    rows = k_rows(name, result)
    outputs.append((folder / "k.csv", inputs_key("k.csv", rows), lambda p: _atomic_bytes(p, _csv_bytes(rows))))
    if figures:
        key = inputs_key("figures", name, result.key, figures_code_hash())
        for e, I in zip(result.eps, result.indices):
            outputs.append((folder / f"map_eps{_eps_tag(e)}.png", key, lambda p, e=e, I=I: qf.plot_substitution_map(
                I, result.ni, result.nv, p, title=f"{name}, ε = {e:g}: k = {preserved_count(I)}")))
        outputs.append((folder / "maps.png", key, lambda p: qf.plot_substitution_maps(
            result.indices, result.eps, result.ni, result.nv, p, title=name)))
        outputs.append((folder / "k_vs_eps.png", key, lambda p: qf.plot_k_vs_eps(
            {name: (result.eps, result.k)}, p, n_images=result.ni * result.nv)))
    _write_keyed(record, f"{name}: quantize outputs", outputs)
    return folder


def write_summary(results: dict, out_dir, figures: bool = True, record: HashRecord | None = None) -> None:
    """k(ε) of all materials of a run: one CSV and Figure 4 (keyed like :func:`write_outputs`)."""
    folder = Path(out_dir) / "quantize"
    record = record if record is not None else output_record(out_dir)
    rows = [r for name, res in results.items() for r in k_rows(name, res)]
    outputs = [(folder / "k.csv", inputs_key("k.csv", rows), lambda p: _atomic_bytes(p, _csv_bytes(rows)))]
    if figures and results:
        n = {res.ni * res.nv for res in results.values()}
        n_images = n.pop() if len(n) == 1 else None
        key = inputs_key("k_vs_eps", [(name, res.key) for name, res in results.items()], n_images,
                         figures_code_hash())
        outputs.append((folder / "k_vs_eps.png", key, lambda p: qf.plot_k_vs_eps(
            {name: (res.eps, res.k) for name, res in results.items()}, p, n_images=n_images)))
    _write_keyed(record, "quantize summary", outputs)
