import numpy as np
import pytest

from stimuli.materials import btf as btf_mod
from stimuli.materials.btf import BTF, BTFError


def test_shape_and_flat_index(small_btf):
    b = small_btf
    assert (b.nv, b.ni) == (6, 11) and b.shape_xy == (5, 4) and b.n_images == 66
    flat = b.flat_images()
    for i, v in [(0, 0), (3, 2), (10, 5)]:
        assert np.array_equal(flat[v * b.ni + i], b.image(i, v))


def test_subset_and_crop(small_btf):
    s = small_btf.subset(lights=[1, 4], views=[0, 5, 2])
    assert (s.ni, s.nv) == (2, 3)
    assert np.array_equal(s.image(1, 2), small_btf.image(4, 2))
    assert s.lights.theta.tolist() == small_btf.lights.theta[[1, 4]].tolist()
    c = small_btf.crop(1, 4, 0, 2)
    assert c.shape_xy == (3, 2)
    assert np.array_equal(c.image(3, 1), small_btf.image(3, 1)[1:4, 0:2])
    with pytest.raises(BTFError, match="outside"):
        small_btf.crop(0, 9, 0, 2)


def test_validation(small_btf):
    with pytest.raises(BTFError, match="shape"):
        BTF(np.zeros((2, 3, 4), np.float32), small_btf.lights, small_btf.views)
    with pytest.raises(BTFError, match="views"):
        BTF(np.zeros((2, 11, 4, 4, 3), np.float32), small_btf.lights, small_btf.views)
    with pytest.raises(BTFError, match="float32"):
        BTF(np.zeros((6, 11, 4, 4, 3), np.uint8), small_btf.lights, small_btf.views)


def test_cache_round_trip_memmap(tmp_path, small_btf):
    p = small_btf.save(tmp_path / "mat")
    assert p.name == "mat.btf" and (p / "images.npy").is_file()
    assert not [q for q in tmp_path.iterdir() if q.name.startswith(".")]  # no temp left
    b = btf_mod.load(p)
    assert isinstance(b.images, np.memmap)
    assert np.array_equal(b.images, small_btf.images)
    assert b.lights == small_btf.lights and b.views == small_btf.views
    assert b.provenance["source"] == "test"
    assert btf_mod.stored_hash(b) == small_btf.content_hash() == b.content_hash()
    # a slice is a different content: its hash is recomputed, not inherited
    assert btf_mod.stored_hash(b.crop(0, 2, 0, 2)) != btf_mod.stored_hash(b)


def test_float16_cache_hash_matches_stored_values(tmp_path, small_btf):
    b = btf_mod.load(small_btf.save(tmp_path / "h", dtype=np.float16))
    assert b.images.dtype == np.float16
    assert b.provenance["content_hash"] == b.content_hash()
    assert np.allclose(b.images, small_btf.images, atol=1e-3)


def test_load_errors(tmp_path):
    with pytest.raises(BTFError, match="not a BTF cache"):
        btf_mod.load(tmp_path)
    (tmp_path / "meta.json").write_text("{}")
    (tmp_path / "images.npy").write_bytes(b"garbage")
    with pytest.raises(BTFError, match="meta.json: format: missing"):
        btf_mod.load(tmp_path)
