"""`stimuli make` on a Dask cluster: the serial build's outputs bit for bit, a killed worker
survived, a task too large for every worker refused before it starts, a failed task named
and a rerun that redoes only it.  The build's own LocalCluster and a running one (``--scheduler``)."""
import hashlib
import logging
import os
import signal
import threading
import time
from dataclasses import replace
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from fixtures.stimuli import write_tiny_config
from stimuli import cli
from stimuli.config import Config
from stimuli.files import LOCK_NAME, OUTPUT_RECORD, parse_temp_name
from stimuli.render.pipeline import compact_object, exposure_from

pytest.importorskip("mitsuba")
distributed = pytest.importorskip("distributed")

#: The tiny database of test_make, with ``max_clipped`` written out (a test sets it to 0).
_config = partial(write_tiny_config, max_clipped=0.05)


def _outputs(out: Path) -> dict:
    """SHA-256 of every output file; the records of stat fingerprints (inodes, times) aside."""
    return {str(p.relative_to(out)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(out.rglob("*"))
            if p.is_file() and p.name not in (OUTPUT_RECORD, "fingerprint.json", LOCK_NAME)}


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    """The serial build of the tiny database: its root and its outputs' hashes."""
    root = tmp_path_factory.mktemp("serial")
    assert cli.main(["-q", "make", "--config", str(_config(root)), "--workers", "1"]) == 0
    return root, _outputs(root / "out")


@pytest.fixture(scope="module")
def cluster():
    """A running cluster of two workers of one task slot and 3 GB each, as a lab's would be."""
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, memory_limit=3e9,
                                  resources={"MEMORY": 3e9}, dashboard_address=None,
                                  silence_logs=logging.ERROR) as c:
        yield c.scheduler_address


def test_a_local_cluster_build_survives_a_killed_worker_is_the_serial_build_and_a_noop_starts_none(
        serial, tmp_path, caplog):
    """The build's own LocalCluster of two workers; the first synthesis that shows its
    temporary folder loses its worker (SIGKILL) and runs again; the outputs are the serial
    build's, bit for bit; a second build starts no cluster, renders nothing, and removes
    the dead worker's leftover, found by the host and pid its name carries."""
    caplog.set_level(logging.INFO)
    cfg = _config(tmp_path)
    materials = tmp_path / "cache" / "materials"
    killed = []

    def kill_first_writer():
        deadline = time.monotonic() + 120
        while not killed and time.monotonic() < deadline:
            for p in materials.glob(".*.btf.tmp-*") if materials.is_dir() else ():
                owner = parse_temp_name(p.name)
                if owner and owner.pid != os.getpid():
                    os.kill(owner.pid, signal.SIGKILL)
                    killed.append(p)
                    return
            time.sleep(0.005)

    watcher = threading.Thread(target=kill_first_writer, daemon=True)
    watcher.start()
    assert cli.main(["make", "--config", str(cfg), "--workers", "2"]) == 0
    watcher.join()
    assert "tasks run on a LocalCluster of 2 workers" in caplog.text
    # tasks of both phases ran there, and the workers' logs reached this process
    assert "materials: 6 tasks (2 reads)" in caplog.text and "synthesised in" in caplog.text
    assert killed, "no synthesis was seen running"
    assert killed[0].exists()                   # the killed task's own, never renamed
    assert _outputs(tmp_path / "out") == serial[1]
    caplog.clear()
    assert cli.main(["make", "--config", str(cfg), "--workers", "2"]) == 0
    assert "tasks run on" not in caplog.text and "up to date; nothing rendered" in caplog.text
    # the keys of the maps the workers drew are in the client's one record: nothing is redrawn
    assert "outputs written" not in caplog.text and "statistics.csv and .png" in caplog.text
    assert not killed[0].exists() and "temporary file of killed builds" in caplog.text
    assert not [p for p in tmp_path.rglob(".*tmp-*")]


def test_a_task_larger_than_every_worker_is_refused_before_it_starts(cluster, tmp_path, capsys):
    cfg = _config(tmp_path, size=256, per_ring=0)          # 81 x 81 images of 256^2: 5.2 GB
    assert cli.main(["make", "--config", str(cfg), "--scheduler", cluster]) == 2
    err = capsys.readouterr().err
    assert "impalla: render needs about" in err and "81 x 81 images of 256x256 texels" in err
    assert "more than any worker may use" in err and "MEMORY = 3.0 GB" in err
    assert not list((tmp_path / "cache").rglob("*.btf*"))    # nothing was started


def test_a_failed_task_names_its_material_and_stage_and_a_rerun_redoes_only_it(serial, cluster, tmp_path,
                                                                               capsys, caplog):
    # the serial build's cache: the materials are done and only the renders run; impalla's
    # clip on 3 % of their pixels, leather_dark's on none
    cfg = _config(tmp_path, cache=str(serial[0] / "cache"), max_clipped=0.0)
    assert cli.main(["make", "--config", str(cfg), "--scheduler", cluster]) == 2
    err = capsys.readouterr().err
    assert "2 tasks failed" in err and "running the build again redoes only these" in err
    for scene in ("sphere-point", "sphere-grace"):
        assert f"{scene} / impalla: render: {scene} / impalla / full:" in err
        assert not list((tmp_path / "out" / "stimuli" / scene / "impalla").glob("*.png"))
        assert (tmp_path / "out" / "stimuli" / scene / "leather_dark" / "render.json").is_file()
    caplog.set_level(logging.INFO)
    cfg.write_text(cfg.read_text().replace("max_clipped = 0.0", "max_clipped = 0.05"))
    assert cli.main(["make", "--config", str(cfg), "--scheduler", cluster]) == 0
    assert "2 of 4 (scene, material) groups to render" in caplog.text
    assert _outputs(tmp_path / "out") == serial[1]


def test_the_exposure_of_compacted_objects_is_that_of_the_whole_ones():
    """What a full-data task ships of its render (the finite radiance of the covered pixels)
    gives the scene's exposure bit for bit, NaN pixels, uncovered ones and a black object included."""
    rng = np.random.default_rng(3)
    objects = []
    for k in range(4):
        radiance = rng.random((12, 10, 3)) * (0 if k == 3 else 2 ** k)
        radiance[rng.random((12, 10)) < 0.2] = np.nan
        objects.append((radiance, rng.random((12, 10)) < 0.7))
    for cfg in (Config(), replace(Config(), render=replace(Config().render, exposure_percentile=60.0))):
        assert exposure_from([compact_object(*o) for o in objects], cfg) == exposure_from(objects, cfg)
