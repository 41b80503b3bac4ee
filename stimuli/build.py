"""The build graph of ``stimuli make``: its stages as tasks, in this process or on a Dask cluster.

The graph (each node a :class:`stimuli.cluster.Task`, each cached by content as in the
serial build, :func:`stimuli.pipeline.make`)::

    per material        read (synthesise or import) ──► statistics (Table 1)
                                                    └─► quantize (A, then I(ε) and k(ε): Section 5)
                        (the quantize task also writes the material's indices and maps; the
                        client keeps their keys in the one record of the output folder)
    the client          Table 1, Figure 4, and the render plan (:func:`stimuli.render.pipeline.plan`)
    per (scene, material) of a scene with work
                        full (the geometry pass and the full-data render) ──► the client: the
                        scene's exposure, from every material of the scene, in the serial order
    per (scene, material) group not up to date
                        render (the full-data image and one per ε, written; ``render.json``)
    the client          manifest.csv, the contact sheet

Materials are independent until rendering, and render groups are independent once their
scene's exposure is known, so the tasks of one phase run side by side, each as soon as
what it reads is there.  A task is planned only where a cache misses: the client first
looks at every material's caches (:func:`stimuli.materials.resolve.cached_material`, the
statistics' and the indices' cache files) and at every group's ``render.json``, and does
the cache hits itself; so a build with nothing to do starts no cluster and imports no
Dask, and a phase with one task runs it in this process (:meth:`stimuli.cluster.Runner.begin`).

Each task's memory is estimated from its inputs (:func:`estimate`: the BTF's shape and
item size, the render's size and samples) and declared as the Dask resource ``MEMORY``;
a task that fits no worker is refused before it starts.  The outputs are those of the
serial build, bit for bit: the same functions compute every value, and the exposure
reads the materials in the serial order (:func:`stimuli.render.pipeline.compact_object`).
"""
from __future__ import annotations

import logging
import operator
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

from stimuli import pipeline
from stimuli.cluster import BASE_BYTES, Runner, Task, TaskError
from stimuli.config import Config
from stimuli.configfile import ConfigError
from stimuli.files import OUTPUT_RECORD, HashRecord, build_lock, format_bytes, output_record
from stimuli.materials import synth
from stimuli.materials.resolve import cached_material, config_directions, material_name, resolve_material
from stimuli.pipeline import (BTFInfo, MaterialDone, btf_info, load_entry, load_version, log_k, make_inputs,
                              material_entries, statistics_cache, statistics_of, write_material,
                              write_render_outputs, write_tables)
from stimuli.progress import bar as progress_bar
from stimuli.reduction.quantize import cache_key, quantize_btf, write_outputs
from stimuli.render.pipeline import (compact_object, exposure_from, full_render, manifest_rows, plan,
                                     render_group, scene_sets, todo_groups, trace_scene, use_config_variant)

log = logging.getLogger("stimuli.build")

#: Overrides ``[cluster] workers`` (as ``--workers`` does, which wins): ``1`` is the serial build.
WORKERS_ENV = "STIMULI_WORKERS"


# --------------------------------------------------------------------------- make
def cluster_settings(cfg: Config, scheduler: str | None = None, workers: int | None = None):
    """``[cluster]`` of ``cfg`` with ``--scheduler``, ``--workers`` and ``$STIMULI_WORKERS`` applied."""
    c = cfg.cluster
    if workers is None and os.environ.get(WORKERS_ENV, "").strip():
        text = os.environ[WORKERS_ENV].strip()
        if not text.isdigit():
            raise ConfigError(f"${WORKERS_ENV}: expected a number of workers >= 0, got {text!r}")
        workers = int(text)
    if workers is not None:
        if workers < 0:
            raise ConfigError(f"--workers {workers}: expected a number >= 0")
        c = replace(c, workers=workers)
    if scheduler is not None:
        c = replace(c, scheduler=scheduler)
    return c


def make(cfg: Config, render: bool = True, scheduler: str | None = None, workers: int | None = None) -> Path:
    """``stimuli make``: :func:`stimuli.pipeline.make`'s outputs, by the build graph.

    Parameters
    ----------
    cfg : Config
    render : bool
        False stops after the statistics and indices (``--no-render``).
    scheduler : str, optional
        A running Dask scheduler's address (default ``[cluster] scheduler``; "" = a
        LocalCluster, started when a phase has two tasks or more).
    workers : int, optional
        LocalCluster workers (default ``$STIMULI_WORKERS``, else ``[cluster] workers``;
        0 = one per core).  1 without a scheduler is the serial build.

    Returns
    -------
    Path
        The output folder.

    Raises
    ------
    TaskError, TaskTooLarge, ClusterError
        A task that failed (naming its material and stage), one that fits no worker, a
        cluster that cannot be used.
    """
    settings = cluster_settings(cfg, scheduler, workers)
    if settings.workers == 1 and not settings.scheduler:
        return pipeline.make(cfg, render)
    names, out, cache = make_inputs(cfg, render)
    with build_lock(cache, out), Runner(settings, (cache, out)) as runner:
        return _make(cfg, names, out, cache, render, runner)


def _make(cfg, names, out, cache, render, runner) -> Path:
    record = output_record(out)
    t0 = time.perf_counter()
    done = material_stages(cfg, names, out, cache, record, runner, render)
    if not render:
        write_tables(done, out, record)
        log.info("--no-render: stimuli not rendered")
        return out
    t1 = time.perf_counter()
    tables = []

    def write_tables_meanwhile():         # this process's work while the workers render
        t = time.perf_counter()
        write_tables(done, out, record)
        tables.append(time.perf_counter() - t)

    rows = render_stages(cfg, material_entries(done), {d.label: d.info for d in done}, out, cache, runner,
                         write_tables_meanwhile)
    t2 = time.perf_counter()
    write_render_outputs(cfg, rows, out, cache, record, t1)
    log.info("timing: materials %.1f s (the cluster's start %.1f s of it), renders %.1f s (Table 1 and "
             "Figure 4 %.1f s of it, in this process while the first renders ran), manifest and contact "
             "sheet %.1f s", t1 - t0, runner.start_seconds, t2 - t1, sum(tables), time.perf_counter() - t2)
    return out


# --------------------------------------------------------------------------- tasks
def read_task(cfg: Config, source: str, cache: Path) -> BTFInfo:
    """Synthesise, import or load a material into the cache; what the later stages need of it."""
    return btf_info(resolve_material(source, cfg.materials, cache, progress=False))


def statistics_task(cfg: Config, source: str, btf_hash: str, cache: Path):
    """Table 1 of the version ``btf_hash`` of a material (:func:`stimuli.pipeline.statistics_of`)."""
    return statistics_of(cfg, source, load_version(cfg, source, btf_hash, cache), progress=False)


class TaskRecord(HashRecord):
    """The output folder's record as a task sees it: read from the folder, never saved; what
    the task stores is handed back (:attr:`stored`) for the build's one record to keep."""

    def __init__(self, path):
        super().__init__(path)
        self.stored: dict = {}

    def store(self, key: str, fingerprints: dict, value: str) -> None:
        super().store(key, fingerprints, value)
        self.stored[key] = (fingerprints, value)

    def save(self) -> bool:
        return True


def quantize_task(cfg: Config, source: str, btf_hash: str, cache: Path, label: str, out: Path):
    """A, then I(ε) and k(ε) of the version ``btf_hash`` of a material (Section 5), and its
    outputs (indices, k(ε), maps; keyed): ``(QuantizeResult, the record entries it wrote)``."""
    q = cfg.quantize
    res = quantize_btf(load_version(cfg, source, btf_hash, cache), q.eps, q.eta, cache, q.method, q.lstar)
    record = TaskRecord(out / OUTPUT_RECORD)
    write_outputs(label, res, out, record=record)
    return res, record.stored


#: The geometry pass a worker traced last, by (scene, directions key): the next task of
#: the same scene and direction sets on that worker uses it again.  One at a time.
_GEOMETRY: dict = {}


def _geometry(group, btf):
    key = (group.scene, group.material.directions_key)
    if key not in _GEOMETRY:
        _GEOMETRY.clear()
        _GEOMETRY[key] = trace_scene(group.scene, btf)
    return _GEOMETRY[key]


def full_task(cfg: Config, group, cache: Path):
    """The full-data render of a group: ``(what the exposure reads of it, the image)``."""
    use_config_variant(cfg)
    btf = load_entry(cfg, group.material, cache)
    img, (radiance, cover) = full_render(_geometry(group, btf), btf, cfg)
    return compact_object(radiance, cover), img


def render_task(cfg: Config, group, cache: Path, exposure: float, full) -> int:
    """Render and write one (scene, material) group at its scene's exposure
    (:func:`stimuli.render.pipeline.render_group`); ``full`` is its :func:`full_task`."""
    use_config_variant(cfg)
    btf = load_entry(cfg, group.material, cache)
    t1 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=1) as writer:
        render_group(group, _geometry(group, btf), btf, cfg, writer, exposure, full[1])
    log.info("%s / %s: %d images in %.1f s", group.scene.name, group.material.label, len(group.keys),
             time.perf_counter() - t1)
    return len(group.keys)


# --------------------------------------------------------------------------- memory
#: Bytes a render holds per sub-pixel sample besides its light weights: the trace's rays
#: and surface interactions, the hit's uv, frame and view weights, the shaded samples
#: (about 590 measured at 800² × 4 samples under the point light, ``bench/cluster.py
#: --estimates``).
SAMPLE_BYTES = 600

def estimate(stage: str, info: BTFInfo, cfg: Config) -> tuple[float, str]:
    """Peak resident bytes of a task of ``stage`` on a BTF of ``info``'s shape, and what it
    was estimated from.

    Every term is an array the stage holds: the BTF's memory-mapped pages (resident once
    read, and counted in a worker's memory), the synthesis' rays of one view, the float64
    chunks of the statistics and of the L* conversion, the L* stack and A (N² float32) of
    the similarity, and for a render the float32 upload of the BTF, the geometry pass
    (:data:`SAMPLE_BYTES` per sub-pixel sample, and its K light weights: K = 3 under the
    point light, up to min(ni, 3·lights) under an environment) and the images; plus
    :data:`stimuli.cluster.BASE_BYTES` for the process.  ``bench/cluster.py --estimates``
    puts each estimate beside its task's measured peak.
    """
    n, P = info.ni * info.nv, info.height * info.width
    btf = n * P * 3 * info.itemsize
    shape = f"{info.nv} x {info.ni} images of {info.height}x{info.width} texels"
    chunk = cfg.statistics.chunk_images * P * 3 * 8
    if stage == "read":
        work = info.ni * P * cfg.materials.supersample ** 2 * 3 * 24
    elif stage == "statistics":
        work = 4 * chunk
    elif stage == "quantize":
        work = n * P * (2 if cfg.quantize.lstar == "float16" else 4) + 2 * n * n * 4 + 2 * chunk
    else:
        r = cfg.render
        samples = r.width * r.height * r.supersample ** 2
        k = 3 if stage.endswith("point") else min(info.ni, 3 * r.n_lights)
        work = n * P * 12 + samples * (SAMPLE_BYTES + 16 * k) + r.width * r.height * 3 * 8 * 10
        shape += f", {r.width}x{r.height} px x {r.supersample ** 2} samples"
    return float(BASE_BYTES + btf + work), shape


def planned_info(source: str, cfg: Config) -> BTFInfo | None:
    """The shape a recipe will be synthesised at (None for a database: known once read)."""
    if Path(source).exists() or source not in synth.RECIPES:
        return None
    m = cfg.materials
    d = len(config_directions(m.per_ring, m.directions))
    return BTFInfo("", "", d, d, m.size, m.size, np.dtype(m.dtype).itemsize)


def _task(stage: str, what: str, fn, args, info: BTFInfo | None, cfg: Config, kind: str | None = None) -> Task:
    memory, basis = estimate(kind or stage, info, cfg) if info is not None else (0.0, "")
    return Task(stage, what, fn, args, memory, basis)


def _read(cfg, name, label, cache) -> Task:
    info = planned_info(name, cfg)
    if info is None:                     # a database: its decoded size, about 12x its files'
        size = sum(f.stat().st_size for f in Path(name).rglob("*") if f.is_file()) \
            if Path(name).is_dir() else Path(name).stat().st_size
        return Task("read", label, read_task, (cfg, name, cache), BASE_BYTES + 12.0 * size,
                    f"{format_bytes(size)} of files")
    return _task("read", label, read_task, (cfg, name, cache), info, cfg)


# --------------------------------------------------------------------------- phases
def material_stages(cfg: Config, names, out: Path, cache: Path, record, runner: Runner,
                    render: bool = False) -> list[MaterialDone]:
    """Every material through read, statistics and quantize; each one's outputs written as
    it is done.  Returns them in the config's order.  With ``render``, the estimates of
    the renders to come are checked (and size a LocalCluster) before anything starts."""
    q = cfg.quantize
    eps = np.unique(np.asarray(list(q.eps), np.float64))          # as quantize_btf takes them
    state: dict[str, dict] = {}
    tasks, planned = [], []

    def stats_and_quantize(label, name, info):
        return [_task("statistics", label, statistics_task, (cfg, name, info.btf_hash, cache), info, cfg),
                _task("quantize", label, quantize_task, (cfg, name, info.btf_hash, cache, label, out), info, cfg)]

    kinds = {"render-point" if s.endswith("/point") else "render-env" for s in cfg.render.scenes} if render else ()

    def renders(label, info):
        return [_task("render", label, render_task, (), info, cfg, kind) for kind in sorted(kinds)]

    for name in names:
        label = material_name(name)
        st = state[label] = {"source": name}
        btf = cached_material(name, cfg.materials, cache)
        if btf is None:
            tasks.append(_read(cfg, name, label, cache))
            info = planned_info(name, cfg)
            if info is not None:           # what its later tasks will need, checked now
                planned += stats_and_quantize(label, name, replace(info, btf_hash="?")) + renders(label, info)
            continue
        info = st["info"] = btf_info(btf)
        planned += renders(label, info)
        if statistics_cache(cfg, info.btf_hash).is_file():
            st["stats"] = statistics_of(cfg, name, btf)
        else:
            tasks.append(stats_and_quantize(label, name, info)[0])
        if (cache / "quantize" / f"{cache_key(info.btf_hash, eps, q.eta, q.method, q.lstar)}.npz").is_file():
            st["result"] = quantize_btf(btf, q.eps, q.eta, cache, q.method, q.lstar)
            write_material(label, st["result"], out, record)
        else:
            tasks.append(stats_and_quantize(label, name, info)[1])
        del btf
    n = sum(3 if t.stage == "read" else 1 for t in tasks)
    runner.begin(n, tasks + planned)
    if n:
        log.info("materials: %d tasks (%d reads); %d of %d materials up to date", n,
                 sum(t.stage == "read" for t in tasks), len(names) - len({t.what for t in tasks}), len(names))
    bar = progress_bar(total=n, desc="stimuli: materials", unit="task", disable=not n)
    for t in tasks:
        runner.submit(t)
    failures = []
    for h in runner.completed():
        t, st = h.task, state[h.task.what]
        bar.update(1)
        bar.set_postfix_str(t.name)
        if h.failed:
            failures.append(runner.error(h))
            if t.stage == "read":
                bar.total -= 2
            continue
        value = runner.result(h)
        if t.stage == "read":
            st["info"] = value
            for follow in stats_and_quantize(t.what, st["source"], value):
                runner.submit(follow)
        elif t.stage == "statistics":
            st["stats"] = value
        else:
            st["result"], stored = value
            for key, (fingerprints, output_key) in stored.items():
                record.store(key, fingerprints, output_key)
            log_k(t.what, st["result"])
    bar.close()
    raise_failures(failures)
    return [MaterialDone(label, st["source"], st["info"], *st["stats"], st["result"])
            for label, st in state.items()]


def render_stages(cfg: Config, entries, infos: dict, out: Path, cache: Path, runner: Runner,
                  meanwhile=None) -> list[dict]:
    """Section 6's stimuli by tasks: the full-data renders of each scene with work, its
    exposure, then each group that is not up to date.  ``infos``: each material's
    :class:`~stimuli.pipeline.BTFInfo` by label, for the estimates; ``meanwhile``, if
    given, is called once the full-data renders are submitted (this process's own work,
    done while the workers render).  Returns the manifest rows.

    The scenes' full-data renders are ordered scene by scene (Dask priorities), so that a
    worker traces each scene's geometry once for the tasks in a row it runs of it, and
    the first scene's exposure, and so its renders, are there first."""
    use_config_variant(cfg)
    groups = plan(cfg, entries, out)
    todo = todo_groups(cfg, groups)
    todo_ids = {id(g) for g in todo}
    scenes = list(dict.fromkeys(g.scene for g in todo))
    # per scene, its groups in the order the exposure reads them
    order = {s: [g for (spec, _), gs in scene_sets([g for g in groups if g.scene == s]).items() for g in gs]
             for s in scenes}
    kind = {s: "render-point" if s.illumination == "point" else "render-env" for s in scenes}

    def what(g):
        return f"{g.scene.name} / {g.material.label}"

    fulls = [(g, _task("full", what(g), full_task, (cfg, g, cache), infos[g.material.label], cfg, kind[s]))
             for s in scenes for g in order[s]]
    runner.begin(len(fulls) + len(todo), [t for _, t in fulls])
    full_of, objects, waiting, failures = {}, {}, {s: len(order[s]) for s in scenes}, []
    rank = {s: i for i, s in enumerate(scenes)}
    for g, t in fulls:
        t.priority = -rank[g.scene]
        full_of[id(g)] = h = runner.submit(t)
        # what the exposure reads of it, on its own: the image stays where it is, for the group's render
        runner.submit(Task("exposure input", t.what, operator.getitem, (h, 0), priority=t.priority))
    if meanwhile is not None:
        meanwhile()
    bar = progress_bar(total=sum(len(g.keys) for g in todo), desc="stimuli: rendering", unit="img",
                       disable=not todo)
    by_what = {what(g): g for g in groups if g.scene in waiting}
    for h in runner.completed():
        t = h.task
        if h.failed:
            if t.stage != "exposure input":     # fails only where its full task did
                failures.append(runner.error(h))
            continue
        g = by_what[t.what]
        if t.stage == "exposure input":
            objects[id(g)] = runner.result(h)
            waiting[g.scene] -= 1
            if waiting[g.scene] == 0:
                exposure = exposure_from([objects.pop(id(x)) for x in order[g.scene]], cfg)
                log.info("%s: exposure %.4g from the full-data renders of %d materials", g.scene.name,
                         exposure, len(order[g.scene]))
                for x in order[g.scene]:
                    full = full_of.pop(id(x))
                    if id(x) in todo_ids:
                        bar.set_postfix_str(f"{x.scene.name}: {x.material.label}")
                        task = _task("render", what(x), render_task, (cfg, x, cache, exposure, full),
                                     infos[x.material.label], cfg, kind[x.scene])
                        task.priority = 1          # before the next scene's full renders: its geometry is there
                        runner.submit(task)
        elif t.stage == "render":
            bar.update(runner.result(h))
    bar.close()
    _GEOMETRY.clear()
    raise_failures(failures)
    return manifest_rows(groups, out, cfg.render.exr, cfg.render.max_clipped)


def raise_failures(failures: list) -> None:
    """Stop the build after its phase if tasks failed: a bug's error as it is; else one
    line per failed task (what it was for, which stage, why) and that a rerun redoes them only."""
    if not failures:
        return
    crash = [e for e in failures if not isinstance(e, TaskError)]
    if crash:
        for e in failures:
            if e is not crash[0]:
                log.error("%s", e)
        raise crash[0]
    if len(failures) == 1:
        raise failures[0]
    raise TaskError(f"{len(failures)} tasks failed (what the others made is kept; running the build again "
                    f"redoes only these):\n  " + "\n  ".join(str(e) for e in failures))


__all__ = ["WORKERS_ENV", "cluster_settings", "make", "read_task", "statistics_task", "quantize_task",
           "full_task", "render_task", "estimate", "planned_info", "material_stages", "render_stages",
           "raise_failures", "TaskRecord"]
