"""experiment.observers.difference_cache: one comparison per distinct pair, keyed by image hashes and metric parameters."""
import json

import pytest

from experiment.observers import difference as D
from experiment.observers.difference_cache import DifferenceCache, StaleManifestError, entry_key
from stimuli.manifest import read_manifest, write_manifest
from fixtures.pairs import write_synthetic_manifest

PARAMS = D.MetricParams(ppd=15.0)


@pytest.fixture(scope="module")
def manifest(tmp_path_factory):
    return write_synthetic_manifest(tmp_path_factory.mktemp("stim"), size=32, materials=["cloth"],
                                    objects=["sphere", "bunny"], eps=(6.0, 18.0))


def test_each_distinct_pair_is_compared_once(manifest, tmp_path):
    rows = read_manifest(manifest)
    distinct = {(r["reference_sha256"], r["test_sha256"]) for r in rows if r["reference_sha256"] != r["test_sha256"]}
    assert len(distinct) == 4 and len(rows) == 6        # 2 objects x (2 eps + 1 catch)
    cache = DifferenceCache(tmp_path / "c")
    s1 = cache.summaries(manifest, rows, PARAMS)
    assert cache.computed == len(distinct) and cache.hits == 0
    again = DifferenceCache(tmp_path / "c")
    s2 = again.summaries(manifest, rows + rows[:2], PARAMS)
    assert again.computed == 0 and again.hits == len(distinct) + sum(
        r["reference_sha256"] != r["test_sha256"] for r in rows[:2])
    assert s1 == s2
    for r in rows:
        d = D.pool(s1[r["stimulus_id"]])
        assert (d == 0.0) == (r["pair_kind"] == "identical")
    # the cached value is the value computed from the files
    r = next(r for r in rows if r["pair_kind"] == "reduction")
    direct = D.compare_files(manifest.parent / r["reference_png"], manifest.parent / r["test_png"], PARAMS)
    assert D.pool(direct) == D.pool(s1[r["stimulus_id"]])
    # other parameters are another entry
    other = cache.summaries(manifest, rows, D.MetricParams(ppd=30.0))
    assert cache.computed == 2 * len(distinct) and D.pool(other[r["stimulus_id"]]) != D.pool(s1[r["stimulus_id"]])
    assert not list((tmp_path / "c").rglob(".*tmp*"))     # atomic writes leave nothing behind


def test_parallel_jobs_give_the_same_summaries(manifest, tmp_path):
    rows = read_manifest(manifest)
    serial = DifferenceCache(tmp_path / "a").summaries(manifest, rows, PARAMS)
    par = DifferenceCache(tmp_path / "b").summaries(manifest, rows, PARAMS, jobs=2)
    assert {k: D.pool(v) for k, v in serial.items()} == {k: D.pool(v) for k, v in par.items()}


def test_key_is_symmetric_for_scielab_only():
    assert entry_key("a" * 64, "b" * 64, PARAMS) == entry_key("b" * 64, "a" * 64, PARAMS)
    flip = D.MetricParams(metric="flip", ppd=15.0)
    assert entry_key("a" * 64, "b" * 64, flip) != entry_key("b" * 64, "a" * 64, flip)
    assert entry_key("a" * 64, "b" * 64, PARAMS) != entry_key("a" * 64, "b" * 64, flip)


def test_stale_manifest_is_an_error(manifest, tmp_path):
    rows = read_manifest(manifest)
    bad = [dict(r) for r in rows]
    i = next(i for i, r in enumerate(bad) if r["pair_kind"] == "reduction")
    bad[i]["test_sha256"] = "0" * 64
    path = write_manifest(manifest.parent / "stale.csv", bad)
    with pytest.raises(StaleManifestError, match="does not match"):
        DifferenceCache(tmp_path / "c").summaries(path, bad, PARAMS)


def test_corrupt_entry_is_recomputed(manifest, tmp_path):
    rows = [r for r in read_manifest(manifest) if r["pair_kind"] == "reduction"][:1]
    cache = DifferenceCache(tmp_path / "c")
    good = cache.summaries(manifest, rows, PARAMS)
    entry = next((tmp_path / "c").rglob("*.json"))
    entry.write_text("{not json")
    again = DifferenceCache(tmp_path / "c")
    assert again.summaries(manifest, rows, PARAMS) == good and again.computed == 1
    json.loads(entry.read_text())                           # rewritten whole


def test_entries_are_written_under_the_build_lock(tmp_path, monkeypatch):
    """A build cleaning the cache folder from another host sees the entry's writer by its
    lock (docs/architecture.md, "Caches"), and leaves its temporary file alone."""
    import experiment.observers.difference_cache as dc
    from stimuli import files

    seen, real = [], dc.atomic_write_text
    monkeypatch.setattr(dc, "atomic_write_text",
                        lambda p, text: seen.append(files.lock_free(tmp_path / "c")) or real(p, text))
    DifferenceCache(tmp_path / "c").put("a" * 64, "b" * 64, PARAMS, D.DifferenceSummary.zero("scielab", 15.0))
    assert seen == [False]
    assert files.lock_free(tmp_path / "c")
