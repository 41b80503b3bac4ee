"""Where the tasks of a build run: in this process, or on a Dask cluster (``dask.distributed``).

:class:`Runner` takes :class:`Task` objects (a function, its arguments, the stage and
the material it is for, and an estimate of its peak memory) and hands back their
outcomes as they finish (:meth:`Runner.completed`).  It runs them

* on a ``LocalCluster`` of this machine (``[cluster] workers`` processes of one task
  slot each; by default one per core, or fewer where the largest task planned would not
  fit in a worker's share of the memory), started only when a phase of the build has at
  least two tasks to run
  (:meth:`Runner.begin`): a build with nothing to do, or with one task, imports no Dask
  and starts no process;
* on a running cluster whose scheduler is ``[cluster] scheduler`` (``--scheduler``):
  a lab's cluster, e.g. started with ``dask-jobqueue`` on SLURM (README, "A build on a
  cluster").  Its workers must see the cache and output folders at the same paths
  (a shared filesystem) and run the same code: :meth:`Runner.start` checks both;
* in this process, one after the other, for a phase with one task, or before a cluster
  was needed.

**Memory.**  Every worker declares its memory as the Dask resource ``MEMORY`` (bytes;
a LocalCluster's workers get their ``memory_limit``, a lab's workers are started with
``--resources MEMORY=BYTES``), and every task asks for its estimate of it, so the
scheduler runs on a worker only the tasks whose estimates fit together.  A task whose
estimate is more than the largest worker declares is refused before it starts
(:class:`TaskTooLarge`, naming the task, the estimate and the limit); a cluster whose
workers declare no ``MEMORY`` is refused too (:class:`ClusterError`).

**Threads.**  A task limits drjit's thread pool and numba's threads to its share of the
worker's cores (:func:`limit_threads`), so that the workers of one machine do not
oversubscribe it.

**Logs, errors, temporary files.**  The records of the project's loggers on a worker
reach the client's handlers (``Client.forward_logging``), at the client's level (a
LocalCluster's own workers say nothing themselves: the client reports their failures).  A task
that fails is named by its material and stage (:class:`TaskError` for a user's mistake,
one line; :class:`TaskCrash` with the worker's traceback for a bug); a task whose
worker dies is run again on another (Dask's ``allowed-failures``); the build runs the
other tasks to the end and then stops, so that a rerun redoes only what failed (every
stage is cached by content).  A task holds the build lock of the cache and output
folders while it runs (:func:`stimuli.files.build_lock`, without cleaning), and its
temporary names carry its host and process id (:func:`stimuli.files.temp_path`), so a
build on another host never removes a running task's files.
"""
from __future__ import annotations

import collections
import logging
import os
import sys
import time
import traceback
import uuid
from dataclasses import dataclass, field
from typing import Callable, Iterator

from stimuli.errors import UserError
from stimuli.files import build_lock, format_bytes, source_hash, this_host
from stimuli.progress import PROJECT_LOGGERS
from stimuli.variant import THREADS_ENV

log = logging.getLogger("stimuli.cluster")

#: The Dask resource every worker declares and every task asks for: bytes of memory.
MEMORY = "MEMORY"
#: Resident bytes of a worker process with numpy, numba and Mitsuba loaded: part of every
#: task's estimate.
BASE_BYTES = 700_000_000
#: Seconds to wait for a scheduler named by ``--scheduler`` to answer.
CONNECT_TIMEOUT_S = 30
#: The modules whose source a worker must share with the client (its tasks' code).
CODE_MODULES = ("stimuli.build", "stimuli.pipeline", "stimuli.render.pipeline", "stimuli.cluster")


class ClusterError(UserError):
    """A cluster that cannot be used: no scheduler at the address, workers without the
    ``MEMORY`` resource, workers that run other code or do not see the build's folders."""


class TaskTooLarge(UserError):
    """A task whose memory estimate is more than any worker may use; refused before it starts."""


class TaskError(UserError):
    """A task that failed on a user's mistake (a bad material, a clipping stimulus): the
    message names the task's material and stage, then the mistake."""


class TaskCrash(RuntimeError):
    """A task that failed on a bug: names the task, its host and process, and carries the
    worker's traceback in its message."""


@dataclass
class Task:
    """One unit of work of the build graph.

    Attributes
    ----------
    stage : str
        What it does (``read``, ``statistics``, ``quantize``, ``full``, ``render``).
    what : str
        What it does it for: a material, or ``scene / material``.
    fn : callable
        A module-level function (workers import it by name).
    args : tuple
        Its arguments; a :class:`Handle` among them is replaced by that task's result.
    memory : float
        Estimated peak resident bytes of the process while it runs (0: no estimate).
    basis : str
        What the estimate was made from, for the message of :class:`TaskTooLarge`.
    priority : int
        Tasks of a higher priority run first among those ready (Dask's ``priority``).
    """

    stage: str
    what: str
    fn: Callable
    args: tuple = ()
    memory: float = 0.0
    basis: str = ""
    priority: int = 0
    key: str = field(default="", repr=False)

    @property
    def name(self) -> str:
        return f"{self.what}: {self.stage}"


@dataclass
class Handle:
    """A submitted task: its Dask future, or (run in this process) its value or error."""

    task: Task
    future: object = None
    value: object = None
    error: BaseException | None = None

    @property
    def failed(self) -> bool:
        if self.future is not None:
            return self.future.status != "finished"
        return self.error is not None


def limit_threads(threads: int) -> None:
    """Let drjit and numba use ``threads`` threads in this process (numba's setting is the
    calling thread's: a task's own).  drjit takes it now if it is loaded, else when
    :func:`stimuli.variant.mitsuba` imports it (``STIMULI_THREADS``)."""
    if threads < 1:
        return
    os.environ[THREADS_ENV] = str(threads)
    import numba
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    dr = sys.modules.get("drjit")
    if dr is not None:
        dr.set_thread_count(threads)


def worker_threads() -> int:
    """A worker's cores divided by its task slots (the share of one task)."""
    try:
        from distributed import get_worker
        slots = get_worker().state.nthreads
    except (ImportError, ValueError):
        slots = 1
    return max(1, len(os.sched_getaffinity(0)) // max(1, slots))


def run_task(fn, name: str, level: int, threads: int, folders, args):
    """What a worker runs for a task: ``fn(*args)`` at the client's log level, with its
    threads limited, holding the build lock of ``folders``; a failure names the task."""
    remote = threads != 0
    if remote:
        for logger in PROJECT_LOGGERS:
            logging.getLogger(logger).setLevel(level)
        limit_threads(threads if threads > 0 else worker_threads())
    try:
        with build_lock(*folders, clean=False):
            return fn(*args)
    except (UserError, FileNotFoundError) as e:       # what run_command reports as the user's mistake
        raise TaskError(f"{name}: {e}") from None
    except Exception as e:
        raise TaskCrash(f"{name} failed on {this_host()} (pid {os.getpid()}): {type(e).__name__}: {e}\n"
                        f"{''.join(traceback.format_exception(e))}") from None


def _check_worker(folders, modules):
    """On a worker: its host, pid, whether it sees the build's folders, and its code's hash."""
    from stimuli.files import LOCK_NAME
    missing = [str(f) for f in folders if not os.path.exists(os.path.join(f, LOCK_NAME))]
    return {"host": this_host(), "pid": os.getpid(), "missing": missing, "code": source_hash(*modules)}


class Runner:
    """Runs :class:`Task` objects in this process or on a Dask cluster (module notes).

    Parameters
    ----------
    cluster : stimuli.config.ClusterConfig
        ``scheduler`` (an address, or "" for a LocalCluster), ``workers``, ``memory_gb``, ``threads``.
    folders : sequence of Path
        The cache and output folders: every task holds their build lock, and a
        cluster's workers must see them.
    level : int
        The logging level of the build, which the tasks log at.
    """

    def __init__(self, cluster, folders=(), level: int | None = None):
        self.cfg = cluster
        self.folders = [str(f) for f in folders]
        self.level = logging.getLogger("stimuli").getEffectiveLevel() if level is None else level
        self.client = None
        self._cluster = None
        self._inline = True
        self._done: collections.deque = collections.deque()
        self._futures: dict = {}
        self._ac = None
        self._need = 0.0                     # the largest estimate planned so far
        self.started = False
        self.start_seconds = 0.0             # how long the cluster took to start (or to connect to)
        self._stream = None                  # Dask's task stream: each task's compute time
        self._stage_of: dict = {}            # task key -> stage
        self._t_started = 0.0

    # ----------------------------------------------------------------- lifetime
    def __enter__(self) -> "Runner":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self.client is not None:
            self._log_busy()
            self.client.close()
            self.client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def begin(self, n_tasks: int, tasks=()) -> None:
        """Start a phase of ``n_tasks`` tasks: on the cluster (started now if need be) when
        there are two or more, else in this process.  The estimates of ``tasks`` (those
        known now) are checked against the workers' memory before anything runs."""
        tasks = sorted(tasks, key=lambda t: -t.memory)      # a refusal names the largest
        self._need = max([self._need] + [t.memory for t in tasks])
        if not self.started and n_tasks >= 2:
            if not self.cfg.scheduler:       # a LocalCluster's workers are known before they start
                self.largest = self._local_plan()[1]
                for t in tasks:
                    self.check(t, force=True)
            self.start()
        self._inline = not self.started
        for t in tasks:
            self.check(t)

    def start(self) -> None:
        """Start the LocalCluster, or connect to ``[cluster] scheduler``; check its workers."""
        t0 = time.perf_counter()
        try:
            from distributed import Client, LocalCluster
        except ImportError as e:         # pragma: no cover - a broken installation
            raise ClusterError(f"stimuli make needs the 'distributed' package for a cluster ({e}); "
                               f"run with --workers 1 for the serial build") from e
        if self.cfg.scheduler:
            try:
                self.client = Client(self.cfg.scheduler, timeout=CONNECT_TIMEOUT_S)
            except (OSError, TimeoutError) as e:
                raise ClusterError(f"no Dask scheduler answers at {self.cfg.scheduler} ([cluster] scheduler "
                                   f"or --scheduler): {e}") from None
            self.threads = self.cfg.threads or -1
            where = f"the cluster at {self.cfg.scheduler}"
        else:
            n, memory, self.threads = self._local_plan()
            # the scheduler and nannies of a LocalCluster live in this process: their news only
            logging.getLogger("distributed").setLevel(logging.WARNING)
            self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                         memory_limit=memory, resources={MEMORY: memory},
                                         # a free port: None still serves HTTP on 8787, and a second
                                         # build on the machine then warns that 8787 is taken
                                         dashboard_address=":0", silence_logs=logging.CRITICAL)
            self.client = Client(self._cluster)
            where = (f"a LocalCluster of {n} worker{'s' if n > 1 else ''} ({format_bytes(memory)}, "
                     f"{self.threads} thread{'s' if self.threads > 1 else ''} each)")
            if not self.cfg.workers and n < len(os.sched_getaffinity(0)):
                where += f", fewer than cores: the largest task needs about {format_bytes(self._need)}"
        self.started = True
        self.client.forward_logging("stimuli")
        self._check_workers(where)
        from distributed import as_completed, get_task_stream
        self._ac = as_completed([])
        self._stream = get_task_stream(self.client)
        self._stream.__enter__()
        self._t_started = time.perf_counter()
        self.start_seconds = self._t_started - t0
        log.info("tasks run on %s (started in %.1f s)", where, self.start_seconds)

    def busy(self) -> tuple[dict, int, float]:
        """What the workers did since the cluster started: compute seconds and tasks by
        stage (from Dask's task stream), the number of workers and the seconds since."""
        self._stream.__exit__(None, None, None)
        by: dict = {}
        for t in self._stream.data:
            stage = self._stage_of.get(t["key"], "other")
            spent = sum(s["stop"] - s["start"] for s in t["startstops"] if s["action"] == "compute")
            seconds, n = by.get(stage, (0.0, 0))
            by[stage] = (seconds + spent, n + 1)
        workers = len(self.client.scheduler_info(n_workers=-1)["workers"])
        return by, workers, time.perf_counter() - self._t_started

    def _log_busy(self) -> None:
        if self._stream is None:
            return
        try:
            by, workers, seconds = self.busy()
        except Exception as e:               # a cluster that went away: the build's outputs are done
            log.debug("no task stream from the cluster: %s", e)
            return
        total = sum(v[0] for v in by.values())
        log.info("timing: %d workers computed %.1f s in the %.1f s since the cluster started (%.0f%% busy): %s",
                 workers, total, seconds, 100 * total / max(1e-9, workers * seconds),
                 ", ".join(f"{stage} {v[0]:.1f} s ({v[1]} task{'s' if v[1] > 1 else ''})"
                           for stage, v in sorted(by.items(), key=lambda kv: -kv[1][0])))

    def _local_plan(self) -> tuple[int, int, int]:
        """A LocalCluster's workers, the memory of each (bytes) and the threads of a task.

        ``[cluster] workers = 0`` is one worker per core, or fewer where the largest task
        planned so far would not fit in a worker's share of this machine's memory (one
        worker has it all)."""
        try:
            from distributed.system import MEMORY_LIMIT      # this machine's, or its cgroup's
        except ImportError as e:         # pragma: no cover - a broken installation
            raise ClusterError(f"stimuli make needs the 'distributed' package for a cluster ({e}); "
                               f"run with --workers 1 for the serial build") from e
        cores = len(os.sched_getaffinity(0))
        n = self.cfg.workers
        if not n:
            fit = int(MEMORY_LIMIT // self._need) if self._need > 0 and self.cfg.memory_gb <= 0 else cores
            n = max(1, min(cores, fit))
        memory = int(self.cfg.memory_gb * 1e9) if self.cfg.memory_gb > 0 else int(MEMORY_LIMIT / n)
        return n, memory, self.cfg.threads or max(1, cores // n)

    def _check_workers(self, where: str) -> None:
        info = self.client.scheduler_info(n_workers=-1)["workers"]
        if not info:
            raise ClusterError(f"{where} has no workers")
        memory = [w.get("resources", {}).get(MEMORY) for w in info.values()]
        if not any(memory):
            raise ClusterError(f"the workers of {where} declare no {MEMORY} resource: start them with "
                               f"--resources {MEMORY}=BYTES (their memory limit; README, \"A build on a "
                               f"cluster\")")
        self.largest = max(m or 0 for m in memory)
        code = source_hash(*CODE_MODULES)
        for addr, got in self.client.run(_check_worker, self.folders, CODE_MODULES).items():
            if got["missing"]:
                raise ClusterError(f"worker {addr} ({got['host']}) does not see {', '.join(got['missing'])}: "
                                   f"the cache and output folders must be on a filesystem every worker "
                                   f"shares, at the same paths")
            if got["code"] != code:
                raise ClusterError(f"worker {addr} ({got['host']}) runs other code than this build "
                                   f"(stimuli's source differs): install the same version there")

    # ----------------------------------------------------------------- tasks
    def check(self, task: Task, force: bool = False) -> None:
        """Refuse ``task`` if its memory estimate is more than the largest worker's ``MEMORY``
        (on a cluster, or with ``force`` before a LocalCluster starts)."""
        if (self.started or force) and task.memory > self.largest:
            basis = f" (estimated from {task.basis})" if task.basis else ""
            raise TaskTooLarge(f"{task.name} needs about {format_bytes(task.memory)} of memory{basis}, more "
                               f"than any worker may use (the largest declares {MEMORY} = "
                               f"{format_bytes(self.largest)}); refused before it starts. Give the workers "
                               f"more memory ([cluster] memory_gb, or --resources {MEMORY}=BYTES on a "
                               f"cluster's workers), or build with --workers 1 (this process, no limit)")

    def submit(self, task: Task) -> Handle:
        """Run ``task`` (now, in this process, or on the cluster); its :class:`Handle`."""
        task.key = f"{task.stage}-{task.what}-{uuid.uuid4().hex[:8]}".replace(" ", "")
        h = Handle(task)
        if self._inline:
            failed = [a for a in task.args if isinstance(a, Handle) and a.failed]
            args = tuple(a.value if isinstance(a, Handle) else a for a in task.args)
            try:
                if failed:                   # as Dask does: a task whose input failed fails with it
                    raise failed[0].error
                h.value = run_task(task.fn, task.name, self.level, 0, self.folders, args)
            except (TaskError, TaskCrash) as e:
                h.error = e
            self._done.append(h)
            return h
        self.check(task)
        args = tuple(a.future if isinstance(a, Handle) else a for a in task.args)
        h.future = self.client.submit(run_task, task.fn, task.name, self.level, self.threads, self.folders,
                                      args, key=task.key, pure=False, priority=task.priority,
                                      resources={MEMORY: task.memory} if task.memory else None)
        self._futures[h.future.key] = h
        self._stage_of[h.future.key] = task.stage
        self._ac.add(h.future)
        return h

    def completed(self) -> Iterator[Handle]:
        """The submitted tasks as they finish (also those submitted while iterating)."""
        while self._done or self._futures:
            if self._done:
                yield self._done.popleft()
                continue
            future = next(self._ac)
            yield self._futures.pop(future.key)

    def result(self, h: Handle):
        """The value of a finished task, fetched from its worker."""
        return h.future.result() if h.future is not None else h.value

    def error(self, h: Handle) -> BaseException:
        """The error of a failed task; a task whose workers kept dying is named as such."""
        if h.future is None:
            return h.error
        e = h.future.exception()
        if type(e).__name__ == "KilledWorker":
            return TaskCrash(f"{h.task.name}: the workers that ran it died again and again ({e}); a worker "
                             f"killed for memory? Its estimate was {format_bytes(h.task.memory)}")
        return e


__all__ = ["MEMORY", "BASE_BYTES", "ClusterError", "TaskTooLarge", "TaskError", "TaskCrash", "Task", "Handle",
           "Runner", "limit_threads", "run_task"]
