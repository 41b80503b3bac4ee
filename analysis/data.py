"""Reading and validating the session files (``results/*.csv``) and their stimuli manifest.

A session file is the contract of :mod:`experiment.session_file` (columns
:data:`~experiment.session_file.FIELDS`, one row per trial), written by the runner
and by the simulated observers alike, and read here only through it.  Its
reader (:func:`experiment.session_file.check_files`) checks, file by file:

* the header: every column of ``session_file.NAMES``, no other, in order;
* every value: its type, required columns non-empty, the allowed values of
  ``trial_type``, ``response``, ``full_side`` and ``timed_out``, ε ≥ 0 and
  finite, rt ≥ 0, a timed-out trial answered "no", no trial number twice.

:func:`load` then checks what only a set of files can show:

* one session per file: the columns that describe the session (participant,
  session, seed, manifest, display, versions) do not change between rows;
* duplicate sessions: a (participant, session) that another file already holds;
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
:mod:`stimuli.typed_csv`) and the column.  A bad file stops the analysis
(:class:`DataError` with all problems) unless ``skip_bad=True``, which drops
it and records why in :attr:`Dataset.skipped`.

The result is columnar (:class:`Trials`: one numpy array per column) so that
thousands of observers stay cheap.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from experiment import session_file
from stimuli.errors import UserError
from stimuli.files import file_sha256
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


class DataError(UserError):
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


def read_session_file(path) -> tuple[FileReport, list]:
    """Parse and check one session file on its own; returns its report and typed rows."""
    return _session_reports([path])[0]


def _session_reports(paths) -> list[tuple[FileReport, list]]:
    """:func:`read_session_file` of each path (read together: one pandas call for many files)."""
    out = []
    for got in session_file.check_files(paths):
        rep = FileReport(got.path)
        problems = [(p.row or 0, str(p)) for p in got.problems]     # (row, message); 0: file or header
        rows, first = [], None
        for r, row in zip(got.numbers, got.rows):
            if first is None:
                first = (r, row)
            changed = [col for col in SESSION_COLUMNS if row[col] != first[1][col]]
            for col in changed:
                problems.append((r, f"row {r}, column {col!r}: {row[col]!r} differs from {first[1][col]!r} on "
                                    f"row {first[0]} (one session per file)"))
            if not changed:
                row["_row"] = r
                rows.append(row)
        if not got.rows and not got.problems:
            problems.append((0, "no trials (a header but no data rows)"))
        for _, msg in sorted(problems, key=lambda p: p[0]):          # stable: row by row, as in the file
            rep.add(msg)
        rep.n_rows = len(rows)
        if first is not None:
            rep.session = {c: first[1][c] for c in SESSION_COLUMNS}
        out.append((rep, rows))
    return out


# ----------------------------------------------------------------------------- the manifest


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
    parsed = _session_reports(paths)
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
        digest = file_sha256(mpath)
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
           "SESSION_COLUMNS", "SHARED_COLUMNS", "CONDITION_COLUMNS"]
