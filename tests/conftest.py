import os

import numpy as np
import pytest

from stimuli.materials.btf import BTF
from stimuli.materials.directions import ring_subset, ubo81

# Every `stimuli make` of the suite is the serial build unless a test asks for a cluster
# (--workers N, --scheduler): a tiny build pays more for starting workers than it gains.
os.environ.setdefault("STIMULI_WORKERS", "1")


@pytest.fixture
def small_btf():
    """A random BTF with ni != nv and non-square texels, so transposes show."""
    rng = np.random.default_rng(7)
    lights = ring_subset(ubo81(), 2)        # 11 lights
    views = ring_subset(ubo81(), 1)         # 6 views
    imgs = rng.random((len(views), len(lights), 5, 4, 3)).astype(np.float32)
    return BTF(imgs, lights, views, {"source": "test"})


@pytest.fixture
def tmp_config(tmp_path):
    """A config whose outputs and caches live under tmp_path (never in the checkout)."""
    p = tmp_path / "config" / "test.toml"
    p.parent.mkdir()
    p.write_text('[output]\ndir = "out"\ncache_dir = "cache"\n')
    return p
