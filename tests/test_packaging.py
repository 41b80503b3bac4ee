"""The package as users get it, and the benchmarks against the current layout.

* Every ``bench/`` script answers ``--help``, and every project import it makes (lazy
  ones inside functions too) names a module and a name that exist: a moved module
  cannot break ``make bench`` unseen.
* The package installed non-editable and without its dependencies (``pip install
  --no-deps --no-build-isolation --target``) runs ``stimuli --help`` and a tiny build
  with the virtual environment's dependencies: the package data (the bunny mesh, the
  Table 3 CSV) travels with the wheel.
"""
from __future__ import annotations

import ast
import importlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCHES = sorted(p for p in (ROOT / "bench").glob("*.py") if p.name != "benchlib.py")
PACKAGES = ("stimuli", "experiment", "analysis")


@pytest.mark.parametrize("script", BENCHES, ids=lambda p: p.name)
def test_bench_script_answers_help(script):
    r = subprocess.run([sys.executable, str(script), "--help"], capture_output=True, text=True, cwd=ROOT,
                       timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "usage:" in r.stdout


@pytest.mark.parametrize("script", BENCHES, ids=lambda p: p.name)
def test_bench_imports_name_existing_modules(script):
    tree = ast.parse(script.read_text(encoding="utf-8"))
    missing = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] in PACKAGES:
            mod = importlib.import_module(node.module)
            for a in node.names:
                if not hasattr(mod, a.name):
                    try:
                        importlib.import_module(f"{node.module}.{a.name}")
                    except ImportError:
                        missing.append(f"{script.name}:{node.lineno}: {node.module}.{a.name}")
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] in PACKAGES:
                    importlib.import_module(a.name)
    assert missing == []


TINY = """
[output]
dir = "out"
cache_dir = "cache"
[materials]
names = ["leather_dark"]
size = 8
per_ring = 1
supersample = 1
[quantize]
eps = [6]
[render]
scenes = ["bunny/point"]
width = 16
height = 16
supersample = 1
"""


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The package installed as a user's ``pip install .`` would, into its own folder."""
    target = tmp_path_factory.mktemp("site")
    build = tmp_path_factory.mktemp("src")
    # build from a copy, so that no build/ or *.egg-info lands in the checkout
    src = build / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".git", ".venv", "out", "cache", "results", "build",
                                                             "*.egg-info", "__pycache__", ".pytest_cache", "bench"))
    r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                        "--target", str(target), str(src)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    _share_numba_caches(ROOT, target)
    return target


def _share_numba_caches(checkout: Path, target: Path) -> None:
    """Let the installed copy load the numba kernels that the checkout's tests compiled already.

    numba's on-disk cache (``__pycache__/*.nbi`` index, ``*.nbc`` code) is valid for a source
    file of the same modification time and size, and holds one entry per bytecode hash and
    signature.  pip gives the installed files new times, so without this the tiny build
    compiles the same kernels a second time (the larger part of its run).  Only a module whose
    installed source is byte-identical gets the checkout's time and caches; where the checkout
    has none (this file run alone), the installed copy compiles its own, as a user's first run
    does.  The tiny build still runs every kernel, from the installed package's own folder.
    """
    for index in (i for pkg in PACKAGES for i in (checkout / pkg).glob("**/__pycache__/*.nbi")):
        rel = index.parent.parent.relative_to(checkout)
        module = index.name.split(".")[0] + ".py"
        src, dst = checkout / rel / module, target / rel / module
        if not dst.exists() or src.read_bytes() != dst.read_bytes():
            continue
        (target / rel / "__pycache__").mkdir(exist_ok=True)
        for f in index.parent.glob(index.name.rsplit(".", 2)[0] + ".*.nb[ic]"):
            shutil.copy2(f, target / rel / "__pycache__" / f.name)
        st = src.stat()
        os.utime(dst, ns=(st.st_atime_ns, st.st_mtime_ns))


def _run(installed, args, cwd):
    env = dict(os.environ, PYTHONPATH=str(installed))
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=cwd, env=env, timeout=600)


def test_installed_package_is_the_one_imported(installed, tmp_path):
    r = _run(installed, ["-c", "import stimuli, experiment, analysis; "
                               "print(stimuli.__file__); print(experiment.__file__); print(analysis.__file__)"],
             tmp_path)
    assert r.returncode == 0, r.stderr
    assert all(line.startswith(str(installed)) for line in r.stdout.split())


def test_installed_package_data_travels(installed, tmp_path):
    code = ("from stimuli.scenes.objects import BUNNY_ASSET, load_bunny_asset; "
            "from analysis.calibration import TABLE3_PATH, load_table3; "
            "assert str(BUNNY_ASSET).startswith({t!r}), BUNNY_ASSET; "
            "assert str(TABLE3_PATH).startswith({t!r}), TABLE3_PATH; "
            "load_bunny_asset(); print(len(load_table3()))").format(t=str(installed))
    r = _run(installed, ["-c", code], tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    assert int(r.stdout.strip()) == 40


def test_installed_stimuli_help_and_tiny_build(installed, tmp_path):
    r = _run(installed, ["-m", "stimuli.cli", "--help"], tmp_path)
    assert r.returncode == 0 and "usage:" in r.stdout
    pytest.importorskip("mitsuba")
    cfg = tmp_path / "config" / "tiny.toml"        # relative paths count from the folder above config/
    cfg.parent.mkdir()
    cfg.write_text(TINY)
    r = _run(installed, ["-m", "stimuli.cli", "make", "--config", str(cfg)], tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    manifest = (tmp_path / "out" / "manifest.csv").read_text().splitlines()
    assert len(manifest) == 2 and "bunny" in manifest[1] and "leather_dark" in manifest[1]
    assert len(list((tmp_path / "out" / "stimuli").rglob("*.png"))) == 2
