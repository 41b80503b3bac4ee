"""The Mitsuba 3 / drjit variant: one choice for the synthesis and the renderer.

``cuda_ad_rgb`` when drjit sees a CUDA device, ``llvm_ad_rgb`` otherwise; the
environment variable ``STIMULI_VARIANT`` (or ``[render] variant``) overrides it.
Mitsuba is imported here, lazily, and nowhere at module level: importing
:mod:`stimuli` stays cheap.  ``STIMULI_THREADS`` (set by a cluster task,
:func:`stimuli.cluster.limit_threads`) sets the size of drjit's thread pool when it is imported.
"""
from __future__ import annotations

import os

import numpy as np

#: Environment variable naming the Mitsuba variant (e.g. ``cuda_ad_rgb`` on a GPU).
VARIANT_ENV = "STIMULI_VARIANT"
DEFAULT_VARIANT = "llvm_ad_rgb"
#: Environment variable with the size of drjit's thread pool; unset = all cores.
THREADS_ENV = "STIMULI_THREADS"

#: The byte boundary every NumPy array handed to drjit starts on (:func:`upload`).
ALIGN = 64

_modules = None


def upload(cls, a, dtype=np.float32):
    """``cls(a)`` for a drjit array type ``cls``, from a contiguous copy of ``a`` (as
    ``dtype``, flattened) that starts on an :data:`ALIGN`-byte boundary.

    drjit reads NumPy memory in place, and its LLVM backend compiles a load from an
    aligned array (``align 32``) differently from one at wherever malloc put it
    (``align 1``): the same kernel on other inputs then hashes differently, misses
    drjit's kernel cache (in memory and on disk, ``~/.drjit``) and is built again by
    LLVM (seconds for the BTF lookup), in every process and every run.  From aligned
    memory a kernel is built once and found again by every later process.  The values
    read are the same either way.
    """
    a, dtype = np.asarray(a), np.dtype(dtype)
    nbytes = a.size * dtype.itemsize
    buf = np.empty(nbytes + ALIGN, np.uint8)
    start = -buf.ctypes.data % ALIGN
    out = buf[start:start + nbytes].view(dtype)
    np.copyto(out.reshape(a.shape), a, casting="unsafe")      # one copy, as astype would make
    return cls(out)


def auto_variant(mi, dr) -> str:
    """``cuda_ad_rgb`` when drjit sees a CUDA device (and the wheel has it), else
    ``llvm_ad_rgb``: the same kernels run on either (docs/architecture.md, "Variants")."""
    try:
        if "cuda_ad_rgb" in mi.variants() and dr.has_backend(dr.JitBackend.CUDA):
            return "cuda_ad_rgb"
    except Exception:  # pragma: no cover - no driver: has_backend may raise on odd setups
        pass
    return DEFAULT_VARIANT


def mitsuba():
    """Import Mitsuba and drjit and select a JIT variant, once.

    ``$STIMULI_VARIANT`` picks the variant (e.g. ``cuda_ad_rgb``; ``auto`` = unset);
    without it an already active ``llvm_*``/``cuda_*`` RGB variant is kept, else
    :func:`auto_variant` chooses (CUDA when a GPU is present, LLVM otherwise).  Raises ``RuntimeError`` with a remedy when the backend is missing.
    """
    global _modules
    if _modules is not None:
        mi = _modules[0]
        cur = mi.variant() or ""
        if cur.split("_")[0] in ("llvm", "cuda") and cur.endswith("_rgb"):
            return _modules
        _modules = None                     # someone switched to a scalar variant: set ours again
    try:
        import drjit as dr
        import mitsuba as mi
    except ImportError as e:  # pragma: no cover - a broken installation
        raise RuntimeError("stimuli needs the 'mitsuba' and 'drjit' packages "
                           f"(pip install 'mitsuba>=3.9,<3.10'): {e}") from e
    threads = os.environ.get(THREADS_ENV, "").strip()
    if threads.isdigit() and int(threads) > 0:
        dr.set_thread_count(int(threads))
    want = os.environ.get(VARIANT_ENV, "").strip()
    if want == "auto":
        want = ""
    current = mi.variant()
    usable = bool(current) and current.split("_")[0] in ("llvm", "cuda") and current.endswith("_rgb")
    target = want or (current if usable else auto_variant(mi, dr))
    try:
        if current != target:
            mi.set_variant(target)
        dr.eval(mi.Float([1.0, 2.0]) * 2.0)      # the backend really runs
    except Exception as e:
        hint = ("Mitsuba's LLVM variants need LLVM >= 16: on Debian/Ubuntu install "
                "'libllvm19' (apt-get install libllvm19; `make setup` does it), or set "
                "DRJIT_LIBLLVM_PATH to a libLLVM.so")
        if target.startswith("cuda"):
            hint = "the CUDA variant needs an NVIDIA GPU and driver; unset STIMULI_VARIANT to use LLVM"
        raise RuntimeError(f"cannot use the Mitsuba variant '{target}' ({e}). {hint}.") from e
    _modules = (mi, dr)
    return _modules
