"""Reading and validating the session files (``results/*.csv``) and their stimuli manifest.

A session file is the contract of :mod:`experiment.session_file` (columns
:data:`~experiment.session_file.FIELDS`, one row per trial), written by the runner
and by the simulated observers alike, and read here only through it.  Its one
reader (:func:`experiment.session_file.check_files`), which the runner's
``--resume`` uses too, checks each file on its own: the header, every value, a
torn last line, one session per file, no trial twice (see that module).

:func:`load` then checks what only a set of files and the manifest can show:

* duplicate sessions: a (participant, session) that another file already holds;
* mixed configurations: every file names the same manifest (by SHA-256), the
  same experiment and the same display/protocol settings; the files in the
  minority are the bad ones;
* the manifest itself: found through ``--manifest`` or the files' ``manifest``
  column, read by :func:`stimuli.manifest.read_manifest`, its SHA-256 equal
  to the files' ``manifest_sha256``;
* unknown stimuli and conditions, by
  :func:`experiment.session_file.manifest_problems` (the runner's check too).

Every problem names the file, the line (the header is line 1) and the column.  A
bad file stops the analysis (:class:`DataError` with all problems) unless
``skip_bad=True``, which drops it and records why in :attr:`Dataset.skipped`.  A
file that holds no trial (the header alone: a session stopped before its first
answer) is not bad: it is left out and named in :attr:`Dataset.empty`, which
``analyze`` logs as a warning.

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
from experiment.session_file import SESSION_COLUMNS
from stimuli.errors import UserError
from stimuli.files import file_sha256
from stimuli.manifest import ManifestError, read_manifest
from stimuli.typed_csv import Problem, where

#: Columns that must agree across all files analysed together (one experiment, one manifest, one display).
SHARED_COLUMNS = ("expName", "manifest_sha256", "screen_width_px", "screen_height_px", "refresh_hz", "gamma",
                  "viewing_distance_m", "screen_width_cm", "object_deg", "timeout_s", "pause_target_s")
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
    first_line: int = 2                              # the line of its first row (the header is line 1)
    no_trial: str | None = None                      # why the file holds no trial (it is left out, not bad)

    @property
    def ok(self) -> bool:
        return not self.problems

    def add(self, problem: Problem):
        self.problems.append(f"{self.path}: {problem}")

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
    design: np.ndarray       # constant | adaptive: the design of the trial's session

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
    empty: tuple              # (path, why) of each file that holds no trial, left out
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
        rep = FileReport(got.path, no_trial=got.no_trial)
        for p in got.problems:
            rep.add(p)
        rep.n_rows = len(got.rows)
        if got.rows:
            rep.session = {c: got.rows[0][c] for c in SESSION_COLUMNS}
            rep.first_line = got.lines[0]
        for row, k in zip(got.rows, got.lines):
            row["_line"] = k
        out.append((rep, got.rows))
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
    empty = tuple((rep.path, rep.no_trial) for rep, _ in parsed if rep.no_trial)
    parsed = [(rep, rows) for rep, rows in parsed if not rep.no_trial]
    good = [(rep, rows) for rep, rows in parsed if rep.ok]
    bad = [rep for rep, _ in parsed if not rep.ok]

    # one experiment, one manifest, one display: the minority files are bad
    if good:
        reports = [rep for rep, _ in good]
        for col in SHARED_COLUMNS:
            ref = _majority(reports, col)
            for rep in reports:
                if rep.ok and rep.session[col] != ref:
                    rep.add(Problem(rep.first_line, col, f"{rep.session[col]!r}, but the other files have {ref!r} "
                                                         "(mixed configurations cannot be analysed together)"))
        # the same session twice
        owner = {}
        for rep in reports:
            key = (rep.session["participant"], rep.session["session"])
            if key in owner and rep.ok:
                rep.add(Problem(rep.first_line, "session", f"participant {key[0]!r} session {key[1]} is already "
                                                           f"in {owner[key]} (duplicate trials)"))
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
                raise DataError(f"{rep.path}: {where(rep.first_line, 'manifest')}: manifest {rep.session['manifest']!r} "
                                "not found (from the working folder or beside the session files); give it with "
                                "--manifest")
        try:
            mrows = read_manifest(mpath)
        except ManifestError as e:
            raise DataError(str(e)) from None
        digest = file_sha256(mpath)
        for rep, rows in good:
            if rep.session["manifest_sha256"] != digest:
                rep.add(Problem(rep.first_line, "manifest_sha256",
                                f"the session ran with manifest {rep.session['manifest_sha256'][:12]}…, but "
                                f"{mpath} has SHA-256 {digest[:12]}…"))
                continue
            for p in session_file.manifest_problems(rows, [r["_line"] for r in rows], mrows, mpath):
                rep.add(p)
        bad += [rep for rep, _ in good if not rep.ok]
        good = [(rep, rows) for rep, rows in good if rep.ok]

    if bad and not skip_bad:
        raise DataError("\n".join(rep.message() for rep in bad)
                        + f"\n{len(bad)} bad file(s); nothing was written (--skip-bad analyses the others)")
    if not good:
        raise DataError("no usable session file" + ("s:\n" + "\n".join(r.message() for r in bad) if bad else "")
                        + "".join(f"\n{p}: no trials ({why})" for p, why in empty))
    return _merge(good, bad, empty, mpath, mrows, timeouts)


def _merge(good, bad, empty, mpath, mrows, timeouts) -> Dataset:
    cols = {k: [] for k in ("participant", "session", "trial", "trial_type", "stimulus_id", "pair_kind", "material",
                            "object", "illumination", "eps", "yes", "rt", "timed_out", "file", "design")}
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
            cols["design"].append(row["design"])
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
    return Dataset(Trials(**arr), tuple(rep for rep, _ in good), tuple(bad), empty, Path(mpath), tuple(mrows),
                   participants)


__all__ = ["DataError", "FileReport", "Trials", "Dataset", "load", "read_session_file", "find_manifest",
           "SHARED_COLUMNS"]
