"""Cache of the per-pair difference summaries, so that simulated observers cost one comparison per pair.

A simulated session of 11 observers × 240 stimuli asks for 2640 answers, but
there are only 240 distinct pairs: the image comparison
(:func:`experiment.observers.difference.compare_files`, ≈ 0.35 s at 800 × 800) is
done once per pair and stored here; every observer then pools the stored
summary (microseconds).  The calibration re-pools the same summaries for every
trial pooling exponent without reading an image again.

Key: SHA-256 of the JSON of (the two PNGs' SHA-256 as the manifest records
them, :meth:`MetricParams.key` — metric, pixels per degree, decoding, kernel
truncation, mask margin and the code version).  For S-CIELAB, which is
symmetric by construction, the two hashes are sorted, so a pair shown the
other way round hits the same entry.  Pooling is applied after the cache, so it
is not part of the key.  Entries are small JSON files
``ROOT/ab/abcdef….json`` written atomically (:mod:`stimuli.files`), under the
build lock of ``ROOT``, so that a build cleaning the cache folder from another host
never takes an entry being written for a leftover; a corrupt or foreign entry is
recomputed, never trusted.

A byte-identical pair (equal hashes; the catch trials) needs no comparison:
its summary is zero without reading the files.  When a pair *is* computed the
files' hashes are checked against the manifest first, so a stale manifest is
an error rather than a wrong cached value.

Each pair is an independent pure job (:func:`compute_entry`), so the loop in
:meth:`DifferenceCache.summaries` maps directly onto a process pool or a Dask
bag; ``jobs > 1`` runs it on local processes.
"""
from __future__ import annotations

import hashlib
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from stimuli.files import atomic_write_text, build_lock
from experiment.observers.difference import DifferenceSummary, MetricParams, compare_files
from stimuli.files import file_sha256
from stimuli.manifest import image_path


class StaleManifestError(ValueError):
    """An image on disk does not match the SHA-256 its manifest row records."""


def entry_key(reference_sha256: str, test_sha256: str, params: MetricParams) -> str:
    shas = [reference_sha256, test_sha256]
    if params.metric == "scielab":
        shas.sort()
    text = json.dumps({"pair": shas, "params": params.key()}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def compute_entry(reference_png, test_png, reference_sha256: str, test_sha256: str,
                  params: MetricParams) -> DifferenceSummary:
    """Compare one pair of files after checking their hashes (the unit of work)."""
    for path, want in ((reference_png, reference_sha256), (test_png, test_sha256)):
        got = file_sha256(path)
        if got != want:
            raise StaleManifestError(f"{path}: SHA-256 {got[:12]}… does not match the manifest's "
                                     f"{want[:12]}…; re-run `make stimuli` or fix the manifest")
    return compare_files(reference_png, test_png, params)


def _job(args):
    return compute_entry(*args)


class DifferenceCache:
    """Summaries of pair differences under ``root``, keyed by image hashes and metric parameters."""

    def __init__(self, root):
        self.root = Path(root)
        self.computed = 0      # comparisons actually run by this object (for benchmarks and tests)
        self.hits = 0

    def path(self, key: str) -> Path:
        return self.root / key[:2] / f"{key}.json"

    def get(self, reference_sha256: str, test_sha256: str, params: MetricParams) -> DifferenceSummary | None:
        p = self.path(entry_key(reference_sha256, test_sha256, params))
        try:
            entry = json.loads(p.read_text(encoding="utf-8"))
            if entry.get("params") != params.key():
                return None
            return DifferenceSummary.from_json(json.dumps(entry["summary"]))
        except (OSError, ValueError, KeyError, TypeError):
            return None

    def put(self, reference_sha256: str, test_sha256: str, params: MetricParams,
            summary: DifferenceSummary) -> Path:
        key = entry_key(reference_sha256, test_sha256, params)
        entry = {"pair": [reference_sha256, test_sha256], "params": params.key(),
                 "summary": json.loads(summary.to_json())}
        with build_lock(self.root, clean=False):
            return atomic_write_text(self.path(key), json.dumps(entry, sort_keys=True))

    def summary(self, reference_png, test_png, reference_sha256: str, test_sha256: str,
                params: MetricParams) -> DifferenceSummary:
        """The cached summary of one pair, computed and stored when missing."""
        if reference_sha256 == test_sha256:
            return DifferenceSummary.zero(params.metric, params.ppd)
        s = self.get(reference_sha256, test_sha256, params)
        if s is not None:
            self.hits += 1
            return s
        s = compute_entry(reference_png, test_png, reference_sha256, test_sha256, params)
        self.computed += 1
        self.put(reference_sha256, test_sha256, params, s)
        return s

    def summaries(self, manifest_path, rows, params: MetricParams, jobs: int = 1,
                  progress=None) -> dict[str, DifferenceSummary]:
        """``{stimulus_id: summary}`` for manifest rows; each distinct pair compared at most once.

        ``progress`` is an optional callable ``(done, total)``.
        """
        out: dict[str, DifferenceSummary] = {}
        todo: dict[str, tuple] = {}          # entry key → job arguments
        wanted: dict[str, list[str]] = {}    # entry key → stimulus ids
        for row in rows:
            sid, ra, rb = row["stimulus_id"], row["reference_sha256"], row["test_sha256"]
            if ra == rb:
                out[sid] = DifferenceSummary.zero(params.metric, params.ppd)
                continue
            s = self.get(ra, rb, params)
            if s is not None:
                self.hits += 1
                out[sid] = s
                continue
            key = entry_key(ra, rb, params)
            wanted.setdefault(key, []).append(sid)
            todo.setdefault(key, (image_path(manifest_path, row["reference_png"]),
                                  image_path(manifest_path, row["test_png"]), ra, rb, params))
        keys = list(todo)
        if jobs > 1 and len(keys) > 1:
            with ProcessPoolExecutor(max_workers=jobs) as ex:
                results = ex.map(_job, [todo[k] for k in keys])
                results = self._store(keys, todo, results, progress)
        else:
            results = self._store(keys, todo, map(_job, (todo[k] for k in keys)), progress)
        for key, s in zip(keys, results):
            for sid in wanted[key]:
                out[sid] = s
        return out

    def _store(self, keys, todo, results, progress):
        done = []
        for n, (key, s) in enumerate(zip(keys, results), start=1):
            _, _, ra, rb, params = todo[key]
            self.put(ra, rb, params, s)
            self.computed += 1
            done.append(s)
            if progress is not None:
                progress(n, len(keys))
        return done
