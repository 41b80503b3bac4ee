"""Reading and validating the session files (``results/*.csv``) and their stimuli manifest.

A session file is the contract of :mod:`experiment.records` (columns
:data:`~experiment.records.FIELDS`, one row per trial), written by the runner
and by the simulated observers alike.  :func:`load` checks, file by file:

* the header: every column of ``records.NAMES``, no other;
* every value: its type, required columns non-empty, the allowed values of
  ``trial_type``, ``response``, ``full_side`` and ``timed_out``, ε ≥ 0 and
  finite, rt ≥ 0, a timed-out trial answered "no";
* one session per file: the columns that describe the session (participant,
  session, seed, manifest, display, versions) do not change between rows;
* duplicate trials: a trial number twice in a file, or a (participant,
  session) that another file already holds;
* unknown stimuli: every ``stimulus_id`` is a row of the manifest, and the
  condition columns (pair_kind, material, object, illumination, ε) agree
  with that row — except that a catch trial (``trial_type`` "catch", the
  row's reference image shown twice) is "identical" at ε = 0;
* mixed configurations: every file names the same manifest (by SHA-256), the
  same experiment and the same display/protocol settings; the files in the
  minority are the bad ones;
* the manifest itself: found through ``--manifest`` or the files' ``manifest``
  column, read by :func:`stimuli.manifest.read_manifest`, its SHA-256 equal
  to the files' ``manifest_sha256``.

Every problem names the file, the row (1 = first data row, as in
:mod:`stimuli.manifest`) and the column.  A bad file stops the analysis
(:class:`DataError` with all problems) unless ``skip_bad=True``, which drops
it and records why in :attr:`Dataset.skipped`.

The result is columnar (:class:`Trials`: one numpy array per column) so that
thousands of observers stay cheap.
"""
from __future__ import annotations

import csv
import hashlib
import io
import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from experiment import records
from stimuli.manifest import ManifestError, read_manifest

#: Columns that describe a session and must not change inside one file.
SESSION_COLUMNS = ("exp_name", "participant", "session", "schedule_seed", "manifest", "manifest_sha256", "date",
                   "screen_width_px", "screen_height_px", "refresh_hz", "gamma", "viewing_distance_m",
                   "screen_width_cm", "object_deg", "timeout_s", "pause_target_s", "observer",
                   "psychopy_version", "python_version", "app_version", "age", "sex", "vision")
#: Columns that must agree across all files analysed together (one experiment, one manifest, one display).
SHARED_COLUMNS = ("exp_name", "manifest_sha256", "screen_width_px", "screen_height_px", "refresh_hz", "gamma",
                  "viewing_distance_m", "screen_width_cm", "object_deg", "timeout_s", "pause_target_s")
#: Condition columns checked against the manifest row of the stimulus.
CONDITION_COLUMNS = ("pair_kind", "material", "object", "illumination", "eps")
_MAX_PROBLEMS = 10
_BY_NAME = {f.name: f for f in records.FIELDS}


class DataError(ValueError):
    """Session files that cannot be analysed; the message lists file, row and column of each problem."""


@dataclass
class FileReport:
    """One session file: what it holds or what is wrong with it."""

    path: Path
    problems: list = field(default_factory=list)
    n_rows: int = 0
    session: dict = field(default_factory=dict)      # the SESSION_COLUMNS values of its first row

    @property
    def ok(self) -> bool:
        return not self.problems

    def add(self, msg: str):
        self.problems.append(f"{self.path}: {msg}")

    def message(self) -> str:
        extra = len(self.problems) - _MAX_PROBLEMS
        lines = self.problems[:_MAX_PROBLEMS]
        if extra > 0:
            lines.append(f"{self.path}: ... and {extra} more problem(s)")
        return "\n".join(lines)


@dataclass(frozen=True)
class Trials:
    """All trials of the files analysed, one array per column (row i = one trial)."""

    participant: np.ndarray
    session: np.ndarray
    trial: np.ndarray
    trial_type: np.ndarray
    stimulus_id: np.ndarray
    pair_kind: np.ndarray
    material: np.ndarray
    object: np.ndarray
    illumination: np.ndarray
    eps: np.ndarray
    yes: np.ndarray          # 1.0 yes, 0.0 no, NaN missing (a timeout with timeouts="missing")
    rt: np.ndarray           # s, NaN when timed out
    timed_out: np.ndarray    # bool
    file: np.ndarray         # index into Dataset.files

    def __len__(self):
        return len(self.eps)

    def select(self, mask) -> "Trials":
        return Trials(**{k: v[mask] for k, v in self.__dict__.items()})


@dataclass(frozen=True)
class Dataset:
    """Validated trials, the manifest they refer to, and what was left out."""

    trials: Trials
    files: tuple              # FileReport of each file analysed
    skipped: tuple            # FileReport of each bad file left out (skip_bad=True)
    manifest_path: Path
    manifest: tuple           # rows of stimuli.manifest.read_manifest
    participants: dict        # participant → dict of optional start-dialog answers and observer kind

    @property
    def manifest_by_id(self) -> dict:
        return {r["stimulus_id"]: r for r in self.manifest}


# ----------------------------------------------------------------------------- one file


def _parse_value(text: str, f: records.Field):
    if text == "":
        if f.required:
            raise ValueError(f"empty, expected {f.doc}")
        return None
    if f.type is str:
        return text
    try:
        v = f.type(text)
    except ValueError:
        kind = "an integer" if f.type is int else "a number"
        raise ValueError(f"expected {kind}, got {text!r}") from None
    if f.type is float and not math.isfinite(v):
        raise ValueError(f"expected a finite number, got {text!r}")
    return v


def _check_row(row: dict) -> list:
    """(column, message) of the value rules beyond types."""
    bad = []
    if row["trial_type"] is not None and row["trial_type"] not in records.TRIAL_TYPES:
        bad.append(("trial_type", f"expected one of {', '.join(records.TRIAL_TYPES)}, got {row['trial_type']!r}"))
    if row["response"] is not None and row["response"] not in records.RESPONSES:
        bad.append(("response", f"expected yes or no, got {row['response']!r}"))
    if row["full_side"] is not None and row["full_side"] not in records.SIDES:
        bad.append(("full_side", f"expected left or right, got {row['full_side']!r}"))
    if row["timed_out"] is not None and row["timed_out"] not in (0, 1):
        bad.append(("timed_out", f"expected 0 or 1, got {row['timed_out']!r}"))
    if row["eps"] is not None and row["eps"] < 0:
        bad.append(("eps", f"expected a number >= 0, got {row['eps']!r}"))
    if row["rt"] is not None and row["rt"] < 0:
        bad.append(("rt", f"expected a time >= 0, got {row['rt']!r}"))
    if row["timed_out"] == 1 and row["response"] == "yes":
        bad.append(("response", "a timed-out trial must be recorded as 'no'"))
    for name in ("session", "trial"):
        if row[name] is not None and row[name] < 1:
            bad.append((name, f"expected a number >= 1, got {row[name]!r}"))
    return bad


def read_session_file(path) -> tuple[FileReport, list]:
    """Parse and check one session file on its own; returns its report and typed rows."""
    path = Path(path)
    rep = FileReport(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        rep.add(f"cannot read ({e.strerror})")
        return rep, []
    except UnicodeDecodeError:
        rep.add("not a UTF-8 text file")
        return rep, []
    reader = csv.reader(io.StringIO(text))
    try:
        header = next(reader)
    except StopIteration:
        rep.add("empty file, expected a header row")
        return rep, []
    except csv.Error as e:
        rep.add(f"not a CSV file ({e})")
        return rep, []
    missing = [n for n in records.NAMES if n not in header]
    unknown = [n for n in header if n not in _BY_NAME]
    dup = [n for n, c in Counter(header).items() if c > 1]
    if missing or unknown or dup:
        if missing:
            rep.add(f"header lacks column(s) {', '.join(missing)}")
        if unknown:
            rep.add(f"header has unknown column(s) {', '.join(unknown)}")
        if dup:
            rep.add(f"header repeats column(s) {', '.join(dup)}")
        return rep, []
    rows, seen_trial = [], {}
    first = None
    try:
        for r, values in enumerate(reader, start=1):
            if not values:
                continue
            if len(values) != len(header):
                rep.add(f"row {r}: {len(values)} fields, expected {len(header)}")
                continue
            raw = dict(zip(header, values))
            row, ok = {}, True
            for name in records.NAMES:
                try:
                    row[name] = _parse_value(raw[name], _BY_NAME[name])
                except ValueError as e:
                    rep.add(f"row {r}, column {name!r}: {e}")
                    ok = False
            if not ok:
                continue
            for col, msg in _check_row(row):
                rep.add(f"row {r}, column {col!r}: {msg}")
                ok = False
            if first is None:
                first = (r, row)
            else:
                for col in SESSION_COLUMNS:
                    if row[col] != first[1][col]:
                        rep.add(f"row {r}, column {col!r}: {row[col]!r} differs from {first[1][col]!r} on row "
                                f"{first[0]} (one session per file)")
                        ok = False
            t = row["trial"]
            if t in seen_trial:
                rep.add(f"row {r}, column 'trial': duplicate trial {t} (also row {seen_trial[t]})")
                ok = False
            else:
                seen_trial[t] = r
            if ok:
                row["_row"] = r
                rows.append(row)
    except csv.Error as e:
        rep.add(f"not a valid CSV file ({e})")
        return rep, []
    if first is None and rep.ok:
        rep.add("no trials (a header but no data rows)")
    rep.n_rows = len(rows)
    if first is not None:
        rep.session = {c: first[1][c] for c in SESSION_COLUMNS}
    return rep, rows


# ----------------------------------------------------------------------------- the manifest


def sha256_file(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def find_manifest(named: str, session_file: Path) -> Path | None:
    """The manifest a session file names: as given (absolute or from the working folder),
    else relative to the session file's folder or the folder above it."""
    p = Path(named)
    cands = [p] if p.is_absolute() else [p, session_file.parent / p, session_file.parent.parent / p]
    for c in cands:
        if c.is_file():
            return c
    return None


# ----------------------------------------------------------------------------- all files


def _majority(reports, col):
    vals = Counter(rep.session[col] for rep in reports)
    top = max(vals.values())
    for rep in reports:                              # ties: the first file in order wins
        if vals[rep.session[col]] == top:
            return rep.session[col]


def load(paths: Sequence, manifest=None, skip_bad: bool = False, timeouts: str = "no") -> Dataset:
    """Read, validate and merge session files (see the module docstring for the checks).

    Parameters
    ----------
    paths : sequence of path
        The session files (``results/*.csv``).
    manifest : path, optional
        The stimuli manifest; default: the one the files name in their
        ``manifest`` column.
    skip_bad : bool
        Leave bad files out (recorded in ``Dataset.skipped``) instead of
        raising :class:`DataError`.
    timeouts : "no" or "missing"
        A timed-out trial counts as "no" (the paper) or as a missing answer.

    Raises
    ------
    DataError
        A bad file without ``skip_bad``, no file left, or no usable manifest.
    """
    if not paths:
        raise DataError("no session files given")
    if timeouts not in ("no", "missing"):
        raise ValueError("timeouts must be 'no' or 'missing'")
    paths = [Path(p) for p in paths]
    dups = [p for p, c in Counter(p.resolve() for p in paths).items() if c > 1]
    if dups:
        raise DataError(f"{dups[0]}: given more than once")
    parsed = [read_session_file(p) for p in paths]
    good = [(rep, rows) for rep, rows in parsed if rep.ok]
    bad = [rep for rep, _ in parsed if not rep.ok]

    # one experiment, one manifest, one display: the minority files are bad
    if good:
        reports = [rep for rep, _ in good]
        for col in SHARED_COLUMNS:
            ref = _majority(reports, col)
            for rep in reports:
                if rep.ok and rep.session[col] != ref:
                    rep.add(f"row 1, column {col!r}: {rep.session[col]!r}, but the other files have {ref!r} "
                            "(mixed configurations cannot be analysed together)")
        # the same session twice
        owner = {}
        for rep in reports:
            key = (rep.session["participant"], rep.session["session"])
            if key in owner and rep.ok:
                rep.add(f"row 1, column 'session': participant {key[0]!r} session {key[1]} is already in "
                        f"{owner[key]} (duplicate trials)")
            elif rep.ok:
                owner[key] = rep.path
        bad += [rep for rep, _ in good if not rep.ok]
        good = [(rep, rows) for rep, rows in good if rep.ok]

    # the manifest
    mpath, mrows = None, None
    if good:
        if manifest is not None:
            mpath = Path(manifest)
            if not mpath.is_file():
                raise DataError(f"{mpath}: manifest not found")
        else:
            for rep, _ in good:
                mpath = find_manifest(rep.session["manifest"], rep.path)
                if mpath is not None:
                    break
            if mpath is None:
                rep = good[0][0]
                raise DataError(f"{rep.path}: row 1, column 'manifest': manifest {rep.session['manifest']!r} not "
                                "found (from the working folder or beside the session files); give it with --manifest")
        try:
            mrows = read_manifest(mpath)
        except ManifestError as e:
            raise DataError(str(e)) from None
        digest = sha256_file(mpath)
        by_id = {r["stimulus_id"]: r for r in mrows}
        for rep, rows in good:
            if rep.session["manifest_sha256"] != digest:
                rep.add(f"row 1, column 'manifest_sha256': the session ran with manifest "
                        f"{rep.session['manifest_sha256'][:12]}…, but {mpath} has SHA-256 {digest[:12]}…")
                continue
            for row in rows:
                m = by_id.get(row["stimulus_id"])
                if m is None:
                    rep.add(f"row {row['_row']}, column 'stimulus_id': {row['stimulus_id']!r} is not in {mpath}")
                    continue
                catch = row["trial_type"] == "catch"
                for col in CONDITION_COLUMNS:
                    # the runner's catch trials show a row's reference image twice: identical, ε = 0
                    if catch and col in ("pair_kind", "eps"):
                        ok = row["pair_kind"] == "identical" and row["eps"] == 0 if col == "pair_kind" else True
                        if not ok:
                            rep.add(f"row {row['_row']}, column 'pair_kind': a catch trial must be 'identical' "
                                    f"with eps 0, got {row['pair_kind']!r} at eps {row['eps']!r}")
                        continue
                    if row[col] != m[col]:
                        rep.add(f"row {row['_row']}, column {col!r}: {row[col]!r}, but {mpath} has {m[col]!r} for "
                                f"{row['stimulus_id']!r}")
        bad += [rep for rep, _ in good if not rep.ok]
        good = [(rep, rows) for rep, rows in good if rep.ok]

    if bad and not skip_bad:
        raise DataError("\n".join(rep.message() for rep in bad)
                        + f"\n{len(bad)} bad file(s); nothing was written (--skip-bad analyses the others)")
    if not good:
        raise DataError("no usable session file" + ("s:\n" + "\n".join(r.message() for r in bad) if bad else ""))
    return _merge(good, bad, mpath, mrows, timeouts)


def _merge(good, bad, mpath, mrows, timeouts) -> Dataset:
    cols = {k: [] for k in ("participant", "session", "trial", "trial_type", "stimulus_id", "pair_kind", "material",
                            "object", "illumination", "eps", "yes", "rt", "timed_out", "file")}
    participants = {}
    for fi, (rep, rows) in enumerate(good):
        s = rep.session
        info = participants.setdefault(s["participant"], {"observer": s["observer"], "age": s["age"],
                                                          "sex": s["sex"], "vision": s["vision"], "sessions": []})
        info["sessions"].append(s["session"])
        for row in rows:
            for k in ("participant", "session", "trial", "trial_type", "stimulus_id", "pair_kind", "material",
                      "object", "illumination", "eps"):
                cols[k].append(row[k])
            to = row["timed_out"] == 1
            cols["timed_out"].append(to)
            cols["yes"].append(float("nan") if (to and timeouts == "missing") else float(row["response"] == "yes"))
            cols["rt"].append(float("nan") if row["rt"] is None or to else row["rt"])
            cols["file"].append(fi)
    arr = {}
    for k, v in cols.items():
        if k in ("eps", "yes", "rt"):
            arr[k] = np.asarray(v, float)
        elif k in ("session", "trial", "file"):
            arr[k] = np.asarray(v, np.int64)
        elif k == "timed_out":
            arr[k] = np.asarray(v, bool)
        else:
            arr[k] = np.asarray(v, dtype=object)
    return Dataset(Trials(**arr), tuple(rep for rep, _ in good), tuple(bad), Path(mpath), tuple(mrows), participants)


__all__ = ["DataError", "FileReport", "Trials", "Dataset", "load", "read_session_file", "find_manifest",
           "sha256_file", "SESSION_COLUMNS", "SHARED_COLUMNS", "CONDITION_COLUMNS"]
