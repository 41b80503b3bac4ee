"""Independent jobs of ``analyze`` in worker processes: the fits (:mod:`analysis.fitting`) and the
figures (:mod:`analysis.pipeline`) share this one pool helper.

The pool forks (where the platform can), so a worker starts with everything the parent has
imported and loaded (NumPy, the compiled fit kernels, SciPy's optimiser) instead of importing
it again.  Jobs are handed out heaviest first (the caller's ``costs``), so that no worker is
left with a long job at the end while the other idles; the results come back in the order of
the jobs, whatever order they finished in.
"""
from __future__ import annotations

from typing import Callable, Sequence


def run_jobs(fn: Callable, jobs: Sequence, workers: int, parallel: bool, bar=None,
             costs: Sequence[float] | None = None, meanwhile: Callable | None = None) -> list:
    """``[fn(job) for job in jobs]``, in a fork pool of up to ``workers`` processes when ``parallel``.

    Parameters
    ----------
    fn : callable
        A module-level function (it is pickled by name).
    jobs : sequence
        Its arguments, one per call; they and the results must pickle.
    workers : int
        Processes of the pool (at most one per job).
    parallel : bool
        Run in a pool (the caller decides when one pays); False: in this process, in order.
    bar : progress bar or None
        Advanced once per finished job (``stimuli.progress.bar``).
    costs : sequence of float or None
        Each job's share of the work: the pool starts them in falling cost (ties in their order).
    meanwhile : callable or None
        Called here once the pool has its jobs, while the workers run them (in a pool only):
        work of a later stage that would otherwise wait, such as an import that every worker
        of the next pool would repeat.
    """
    out = [None] * len(jobs)
    if not parallel:
        for i, j in enumerate(jobs):
            out[i] = fn(j)
            if bar is not None:
                bar.update()
        return out
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    order = range(len(jobs)) if costs is None else sorted(range(len(jobs)), key=lambda i: -costs[i])
    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
    with ProcessPoolExecutor(max_workers=max(1, min(workers, len(jobs))), mp_context=ctx) as ex:
        futs = {ex.submit(fn, jobs[i]): i for i in order}
        if meanwhile is not None:
            meanwhile()
        for fu in as_completed(futs):
            out[futs[fu]] = fu.result()
            if bar is not None:
                bar.update()
    return out


__all__ = ["run_jobs"]
