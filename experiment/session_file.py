"""The session file: ``results/{participant}_{expName}_{date}.csv``, one row per trial.

This is the contract between the runner (and the simulated observers, which write
exactly the same files) and the analysis (docs/architecture.md, "File contracts").
Every row is complete on its own: condition, response and the display and software
it was collected with, so that a file copied out of context still says what it is.
The columns are :data:`FIELDS`; the typed-CSV mechanism of :mod:`stimuli.typed_csv`
formats, reads and validates them.

The file survives a kill.  PsychoPy's ExperimentHandler writes its data only at
exit, so a crash, a kill -9 or a power cut during the paper's 40-minute sessions
(Section 6) would lose every answer.  :class:`SessionFile` instead

* creates the file exclusively (``O_EXCL``): an existing file is never
  overwritten; a clash of names gets a new name, never the old file;
* writes the header, then each trial as one ``write`` of one complete line,
  followed by ``fsync`` of the file (and, once, of its folder, so the new
  name itself survives a power cut) before the next trial starts; SIGINT and
  SIGTERM wait until that line is written;
* on ``--resume`` repairs a torn last line (:func:`torn_tail`): the partial
  bytes are moved to a sidecar file ``NAME.csv.torn-TIME`` and logged, the
  file is cut back to its last complete line, and appending continues
  (:func:`repair_torn_tail`).

One session has one writer: :func:`session_lock` holds an ``fcntl.flock`` on
``{participant}_{expName}_session{N}.lock`` beside the files for the whole run.

One reader, :func:`check_files`, states what a valid session file is, for the
runner's ``--resume`` and for the analysis alike, every problem collected:

* the typed cells and row rules of :data:`TABLE` (types, allowed values, ε ≥ 0,
  rt ≥ 0, a timed-out trial answered "no");
* a torn last line (:func:`torn_tail`) is a problem of its own, which the runner
  repairs and the analysis refuses;
* one session per file: the :data:`SESSION_COLUMNS` do not change between rows;
* no trial twice: not the same trial number, not the same main or practice
  stimulus twice (the schedule shows a main stimulus once per participant and a
  practice stimulus once per session), not the same catch stimulus at the same
  onset (catch trials may repeat a stimulus; one onset flip is one presentation),
  nor in an adaptive session (``design``) the same main stimulus at the same onset
  (QUEST+ may show an ε again).

The ``design`` column (constant | adaptive) was added last (:data:`ADDED`): a file
written before it is a constant-design session, read as one and appended to in its
own layout (:class:`SessionFile` sees which).

A file that holds no trial (the header alone, or less: a run stopped before its
first answer) is not bad: :attr:`SessionRead.empty`, which the runner ignores and
the analysis leaves out with a warning.  :func:`manifest_problems` checks rows
against the manifest they name; :func:`continuation_problems` checks that the rows
a resumed run will add keep the session's :data:`SESSION_COLUMNS`.  A message
points into a file by its line (the header is line 1), through
:func:`stimuli.typed_csv.where`.

A generator that has a whole session at once (``analysis.synthetic``) writes the
same lines with :func:`write_rows`.

Pure I/O: importing it pulls in neither PsychoPy nor a renderer (pandas only when
a file is read).
"""
from __future__ import annotations

import contextlib
import csv
import errno
import fcntl
import os
import platform
import re
import signal
import socket
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Iterable, Sequence

from stimuli.errors import UserError
from stimuli.files import atomic_write_text
from stimuli.typed_csv import Column, Problem, Read, Table, TableError, where

from experiment.config import DESIGNS, DisplaySection, TimingSection

TRIAL_TYPES = ("main", "catch", "practice")
RESPONSES = ("yes", "no")
SIDES = ("left", "right")

#: Columns of a session file, in order.  ``required=False`` fields may be empty.
FIELDS: tuple[Column, ...] = (
    Column("expName", str, "experiment name from the config ([experiment] name); PsychoPy's name for it"),
    Column("participant", str, "participant id (letters, digits, '-', '_')"),
    Column("session", int, "session number, 1-based"),
    Column("trial", int, "trial number within the session, 1-based, in presentation order", unique=True),
    Column("trial_type", str, "main | catch (identical pair) | practice", allowed=TRIAL_TYPES),
    Column("stimulus_id", str, "stimulus_id of the manifest row shown"),
    Column("pair_kind", str, "pair_kind of the manifest row"),
    Column("material", str, "condition: material"),
    Column("object", str, "condition: object"),
    Column("illumination", str, "condition: illumination"),
    Column("eps", float, "condition: ε (0 for catch trials)"),
    Column("full_side", str, "left | right: where the reference (full-data) image was shown", allowed=SIDES),
    Column("response", str, "yes | no ('no' when timed out)", allowed=RESPONSES),
    Column("rt", float, "response time in s from the onset flip (empty when timed out)", required=False),
    Column("timed_out", int, "1 when no key came within the timeout, else 0", allowed=(0, 1)),
    Column("onset", float, "onset flip time in s on the session clock"),
    Column("pause_s", float, "measured blank pause before this trial, s (empty for the first)", required=False),
    Column("schedule_seed", int, "seed of the randomised order (from participant and config)"),
    Column("manifest", str, "path of the stimuli manifest"),
    Column("manifest_sha256", str, "SHA-256 of the manifest file"),
    Column("date", str, "session start, ISO 8601 local time"),
    Column("screen_width_px", int, "configured display width, px"),
    Column("screen_height_px", int, "configured display height, px"),
    Column("refresh_hz", float, "configured refresh rate, Hz"),
    Column("gamma", float, "configured display gamma"),
    Column("viewing_distance_m", float, "configured viewing distance, m"),
    Column("screen_width_cm", float, "configured visible screen width, cm"),
    Column("object_deg", float, "configured visual angle of the object, degrees"),
    Column("window_width_px", int, "actual window width, px", required=False),
    Column("window_height_px", int, "actual window height, px", required=False),
    Column("measured_refresh_hz", float, "measured frame rate, Hz (empty when not measured)", required=False),
    Column("timeout_s", float, "configured response timeout, s"),
    Column("pause_target_s", float, "configured pause, s"),
    Column("observer", str, "human | simulated:weibull | simulated:image"),
    Column("psychopy_version", str, "PsychoPy version (empty for simulated observers)", required=False),
    Column("python_version", str, "Python version"),
    Column("app_version", str, "version of this package"),
    Column("age", int, "optional, from the start dialog", required=False),
    Column("sex", str, "optional, from the start dialog", required=False),
    Column("vision", str, "optional: normal | corrected", required=False),
    Column("design", str, "constant (every stimulus once) | adaptive (QUEST+ chose each main trial's eps)",
           allowed=DESIGNS),
)
NAMES = tuple(f.name for f in FIELDS)

#: Columns renamed since files were first written, ``{old name: name}``: files with the
#: old header are read (and resumed) as if they had today's.  ``exp_name`` became
#: ``expName``, the name PsychoPy's own data files give the experiment name.
RENAMED = {"exp_name": "expName"}

#: Columns added since files were first written, ``{name: the value of a file without it}``:
#: a file written before ``design`` was added is a constant-design session, read (and
#: resumed, keeping its own header) as such.
ADDED = {"design": "constant"}

#: Columns that describe the session and keep one value in all rows of a file (one
#: session per file): a resumed run must write the same values (:func:`continuation_problems`).
SESSION_COLUMNS = ("expName", "participant", "session", "schedule_seed", "manifest", "manifest_sha256", "date",
                   "screen_width_px", "screen_height_px", "refresh_hz", "gamma", "viewing_distance_m",
                   "screen_width_cm", "object_deg", "timeout_s", "pause_target_s", "observer",
                   "psychopy_version", "python_version", "app_version", "age", "sex", "vision", "design")
#: Condition columns that repeat the manifest row of the stimulus (:func:`manifest_problems`).
CONDITION_COLUMNS = ("pair_kind", "material", "object", "illumination", "eps")


class DataFileError(TableError):
    """A session file that cannot be used; the message names the file, line and column."""


class SessionLockedError(UserError):
    """Another run holds the session's lock; the message names the lock file and its holder."""


def _rules(row: dict):
    """The value rules of a row beyond each cell's type and allowed values: (column, message)."""
    if row["eps"] < 0:
        yield "eps", f"expected a number >= 0, got {row['eps']!r}"
    if row["rt"] is not None and row["rt"] < 0:
        yield "rt", f"expected a time >= 0, got {row['rt']!r}"
    if row["timed_out"] == 1 and row["response"] == "yes":
        yield "response", "a timed-out trial must be recorded as 'no'"
    for name in ("session", "trial"):
        if row[name] < 1:
            yield name, f"expected a number >= 1, got {row[name]!r}"


#: The session file's contract.  The header is exactly :data:`NAMES` in order: the
#: runner appends lines to existing files.
TABLE = Table(FIELDS, DataFileError, "session file", rule=_rules, renamed=RENAMED, added=ADDED)
HEADER = TABLE.header
#: Every header a session file may start with, as bytes: today's, then those of older versions.
KNOWN_HEADERS = tuple(h.encode() for h in (HEADER, *TABLE.old_headers))


def header_of(data: bytes) -> bytes | None:
    """The known header (:data:`KNOWN_HEADERS`) that a file's bytes start with, or None."""
    return next((h for h in KNOWN_HEADERS if data.startswith(h)), None)
#: PsychoPy's data.getDateStr() format, used in the file name.
FILE_DATE = "%Y-%m-%d_%Hh%M.%S.%f"
_FILE_DATE_RE = r"(\d{4}-\d\d-\d\d_\d\dh\d\d\.\d\d\.\d{3})(?:-(\d+))?"

try:
    from importlib.metadata import version as _pkg_version
    #: The ``app_version`` column: the installed version of this package.
    APP_VERSION = _pkg_version("btf-reduction-lab")
except Exception:  # pragma: no cover - running from a checkout that was not installed
    APP_VERSION = "0+unknown"


def result_filename(participant: str, exp_name: str, date: str) -> str:
    """PsychoPy's naming convention: ``{participant}_{expName}_{date}.csv``."""
    return f"{participant}_{exp_name}_{date}.csv"


def file_date(now: datetime) -> str:
    """``2026-05-01_14h30.12.345``: PsychoPy's date string (milliseconds)."""
    return now.strftime(FILE_DATE)[:-3]


def setup_fields(display: DisplaySection, timing: TimingSection, psychopy_version: str | None = None,
                 design: str = "constant") -> dict:
    """The columns that record the configured display, protocol, design and software of a
    session (the same in each of its rows): what the runner and every simulator write."""
    d = display
    return dict(design=design, screen_width_px=d.width_px, screen_height_px=d.height_px, refresh_hz=d.refresh_hz, gamma=d.gamma,
                viewing_distance_m=d.viewing_distance_m, screen_width_cm=d.screen_width_cm,
                object_deg=d.object_deg, timeout_s=timing.timeout_s, pause_target_s=timing.pause_s,
                psychopy_version=psychopy_version, python_version=platform.python_version(),
                app_version=APP_VERSION)


def format_row(row: dict) -> str:
    """One complete CSV line (with its newline) of a session-file row."""
    return TABLE.line(row)


def write_rows(path, rows: Iterable[dict]) -> Path:
    """A finished session at once: the header and the lines :class:`SessionFile` writes,
    written atomically (temporary name, then rename)."""
    return atomic_write_text(path, TABLE.text(rows))


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:                      # e.g. Windows: folders cannot be opened
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def _signals_held():
    """SIGINT and SIGTERM that come inside the block are handled when it ends.

    Python runs signal handlers in the main thread between bytecodes, whichever thread
    the signal reached (PsychoPy's keyboard backend has threads of its own, so masking
    the main thread would not do): the block swaps in handlers that only take note,
    then puts the old ones back and calls them for what came meanwhile."""
    held = (signal.SIGINT, signal.SIGTERM)
    came = []
    try:
        old = {s: signal.signal(s, lambda signum, frame: came.append(signum)) for s in held}
    except ValueError:                   # not the main thread: no handler can be swapped here
        yield
        return
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        for s in dict.fromkeys(came):
            handler = old[s]
            if callable(handler):
                handler(s, None)         # e.g. KeyboardInterrupt, or the runner's stop on SIGTERM
            elif handler == signal.SIG_DFL:
                signal.raise_signal(s)   # the default action (end the process), now that the line is whole


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


class SessionFile:
    """An open session file, appended one fsynced row at a time."""

    def __init__(self, path: Path, fd: int, durable: bool = True, added: bool = True):
        self.path, self._fd, self.durable = Path(path), fd, durable
        #: Whether the file's header has the :data:`ADDED` columns (False: a file written
        #: before them, appended to in its own layout).
        self.added = added

    @classmethod
    def create(cls, folder, participant: str, exp_name: str, now: datetime,
               durable: bool = True) -> "SessionFile":
        """A new file ``{participant}_{exp_name}_{date}.csv`` in ``folder``, with its header.

        Never opens an existing file: if the name is taken (two sessions in the
        same millisecond), ``-1``, ``-2`` ... is added to the date.
        """
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        date = file_date(now)
        for k in range(1000):
            path = folder / result_filename(participant, exp_name, date if k == 0 else f"{date}-{k}")
            try:
                fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o644)
            except FileExistsError:
                continue
            break
        else:  # pragma: no cover - 1000 files in one millisecond
            raise DataFileError(f"{folder}: no free file name for {participant} {exp_name} {date}")
        self = cls(path, fd, durable)
        _write_all(fd, HEADER.encode("utf-8"))
        os.fsync(fd)
        _fsync_dir(folder)
        return self

    @classmethod
    def open_append(cls, path, durable: bool = True) -> "SessionFile":
        """Append to an existing, repaired session file (see :func:`repair_torn_tail`)."""
        path = Path(path)
        with open(path, "rb") as f:
            head = f.readline()
        added = (header_of(head) or HEADER.encode()).rstrip(b"\n").endswith(("," + ",".join(ADDED)).encode())
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | getattr(os, "O_BINARY", 0))
        return cls(path, fd, durable, added)

    def append(self, row: dict) -> None:
        """Write one complete row; it is on disk when this returns (``durable``).

        Ctrl-C and SIGTERM are held back while the line is written and synced: the
        runner stops on them by raising, and a raise between two ``write`` calls of
        one line would tear it.  A file written before the :data:`ADDED` columns gets its
        own layout, the row's values of them being those such a file means."""
        if not self.added:
            odd = [c for c, v in ADDED.items() if row.get(c, v) != v]
            if odd:
                raise DataFileError(f"{self.path}: written before column(s) {', '.join(odd)}, which this "
                                    f"row sets to {', '.join(repr(row[c]) for c in odd)}")
            line = TABLE.line_before_added({k: v for k, v in row.items() if k not in ADDED}).encode("utf-8")
        else:
            line = format_row(row).encode("utf-8")
        with _signals_held():
            _write_all(self._fd, line)
            if self.durable:
                os.fsync(self._fd)

    def close(self) -> None:
        if self._fd is not None:
            os.fsync(self._fd)
            os.close(self._fd)
            self._fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def torn_tail(data: bytes) -> int | None:
    """Where the torn last line of a session file's bytes starts, or None when it has none.

    The one rule, for the repair (:func:`repair_torn_tail`) and the reader alike.  The
    last line is torn when

    * the file does not end with a newline: every line is written with its newline in
      one ``write``, so a missing newline is a write cut short or a power cut, even
      when the fields look complete (the last field, ``vision``, may have lost letters);
    * it holds NUL bytes (a power cut can leave the new size with blocks of zeros); or
    * it has fewer fields than the header (a prefix of a row).

    A last line with every field and its newline is a row, never torn: a bad value
    in it is a problem of that row, refused like any other.  Blank lines are skipped
    by the reader and are not torn.  Only the last line can be torn: each row is
    fsynced before the next is written.
    """
    header = header_of(data)
    if header is None or len(data) == len(header):
        return None
    if not data.endswith(b"\n"):
        return data.rfind(b"\n") + 1
    start = data.rfind(b"\n", 0, len(data) - 1) + 1
    line = data[start:]
    if b"\x00" in line:
        return start
    try:
        text = line.decode("utf-8")
    except UnicodeDecodeError:
        return start
    if not text.strip():
        return None
    fields = len(next(csv.reader([header.decode("utf-8")])))
    return start if len(next(csv.reader([text]))) < fields else None


def holds_no_trial(data: bytes) -> bool:
    """Whether a file's bytes are the header or less (a prefix of it, NULs after it):
    what :meth:`SessionFile.create` leaves when the run stops before the first answer."""
    text = data.rstrip(b"\x00")
    return any(h.startswith(text) for h in KNOWN_HEADERS)


def repair_torn_tail(path, log=None) -> Path | None:
    """Cut a torn last line (:func:`torn_tail`) off ``path`` into a sidecar file; return
    the sidecar or None when there was nothing to cut.

    A file whose first line is not the header is not ours to fix and raises
    :class:`DataFileError`; so does anything wrong above the last line (the reader
    names it).
    """
    path = Path(path)
    data = path.read_bytes()
    if header_of(data) is None:
        raise DataFileError(f"{path}: {where(1)}: not the session-file header; not a file of this runner "
                            f"(or from another version of experiment/session_file.py)")
    cut = torn_tail(data)
    if cut is None:
        return None
    stamp = datetime.now().strftime("%Y%m%dT%H%M%S")
    sidecar = path.with_name(f"{path.name}.torn-{stamp}")
    k = 1
    while sidecar.exists():
        sidecar = path.with_name(f"{path.name}.torn-{stamp}-{k}")
        k += 1
    # Sidecar first (fsynced), then truncate: a crash in between leaves both copies, never none.
    with open(sidecar, "xb") as f:
        f.write(data[cut:])
        f.flush()
        os.fsync(f.fileno())
    with open(path, "r+b") as f:
        f.truncate(cut)
        f.flush()
        os.fsync(f.fileno())
    _fsync_dir(path.parent)
    if log is not None:
        at = where(data[:cut].count(b"\n") + 1)
        log(f"{path}: torn last line ({at}, {len(data) - cut} bytes) moved to {sidecar.name}")
    return sidecar


@dataclass
class SessionRead(Read):
    """What :func:`check_files` found in one session file: its valid rows and their lines,
    every problem, the torn last line (also among the problems) and whether the file
    holds no trial at all."""

    torn: Problem | None = None
    no_trial: str | None = None     # why the file holds no trial (None: it has rows or problems)

    @property
    def empty(self) -> bool:
        """No trial and nothing wrong: the header alone (or less), left by a run that
        stopped before its first answer."""
        return self.no_trial is not None

    def message(self, limit: int = 10) -> str:
        """Every problem on its own line, ``FILE: line L, column 'NAME': ...`` (at most ``limit``)."""
        lines = [f"{self.path}: {p}" for p in self.problems[:limit]]
        if len(self.problems) > limit:
            lines.append(f"{self.path}: ... and {len(self.problems) - limit} more problem(s)")
        return "\n".join(lines)


#: What a torn last line is called, and what to do about it.
TORN_ADVICE = ("a torn last line, as a kill or power cut while writing leaves; `experiment run ... --resume` "
               "moves it to a sidecar file and shows that trial again")


def _file_rules(rows: list, lines: list):
    """The rules of a whole file: one session, no trial twice; yields Problems."""
    if not rows:
        return
    first, first_line = rows[0], lines[0]
    seen = {}
    for row, k in zip(rows, lines):
        for col in SESSION_COLUMNS:
            if row[col] != first[col]:
                yield Problem(k, col, f"{row[col]!r} differs from {first[col]!r} on line {first_line} "
                                      f"(one session per file)")
        kind = row["trial_type"]
        # Where the schedule puts a stimulus: a main one once per participant, a practice one
        # once per session; catch trials (and the adaptive design's main trials, whose ε QUEST+
        # may choose again) may repeat a stimulus, but not at the same onset flip.
        repeats = kind == "catch" or (kind == "main" and row["design"] == "adaptive")
        key = (kind, row["stimulus_id"]) + ((row["onset"],) if repeats else ())
        if key in seen:
            what = f"the same {kind} stimulus {row['stimulus_id']!r}" + (" at the same onset" if repeats
                                                                           else "")
            yield Problem(k, "stimulus_id", f"{what} as line {seen[key]} (trial {row['trial']}: a duplicated "
                                            f"row with a new trial number?)")
        else:
            seen[key] = k


def check_files(paths: Sequence) -> list[SessionRead]:
    """Read and validate session files by the rules of the module docstring, every
    problem of each collected (each names its line, the header being line 1)."""
    paths = [Path(p) for p in paths]
    data = []
    for p in paths:
        try:
            data.append(p.read_bytes())
        except OSError:
            data.append(None)                             # the table reader names the error
    out = []
    for raw, got in zip(data, TABLE.check_many(paths, data=data)):
        r = SessionRead(got.path, got.rows, got.lines, got.problems)
        out.append(r)
        if raw is None:
            continue
        if holds_no_trial(raw):
            r.problems = []                               # (the table reader saw a broken header)
            text = raw.rstrip(b"\x00")
            r.no_trial = ("an empty file" if not text else
                          "a header but no data rows" if text in KNOWN_HEADERS else "a header cut short")
            continue
        cut = torn_tail(raw)
        if cut is not None:
            k = raw[:cut].count(b"\n") + 1
            r.torn = Problem(k, None, TORN_ADVICE)
            r.problems = [p for p in r.problems if p.line != k] + [r.torn]
            keep = [i for i, line in enumerate(r.lines) if line != k]
            r.rows, r.lines = [r.rows[i] for i in keep], [r.lines[i] for i in keep]
        r.problems += list(_file_rules(r.rows, r.lines))
        r.problems.sort(key=lambda p: p.line or 0)        # stable: file, then line by line
        if not r.rows and not r.problems:
            r.no_trial = "a header but no data rows"
    return out


def read_rows(path) -> list[dict]:
    """The typed rows of a valid session file; else :class:`DataFileError` with every
    problem (see :func:`check_files`)."""
    got = check_files([path])[0]
    if got.problems:
        raise DataFileError(got.message())
    return got.rows


def manifest_problems(rows: list, lines: list, manifest_rows, manifest_path) -> list[Problem]:
    """Problems of rows against the manifest they were drawn from: every ``stimulus_id``
    is a manifest row, and the condition columns repeat it, except that a catch trial
    (the row's reference shown twice) is "identical" at ε = 0."""
    by_id = {m["stimulus_id"]: m for m in manifest_rows}
    out = []
    for row, k in zip(rows, lines):
        m = by_id.get(row["stimulus_id"])
        if m is None:
            out.append(Problem(k, "stimulus_id", f"{row['stimulus_id']!r} is not in {manifest_path}"))
            continue
        if row["trial_type"] == "catch":
            if not (row["pair_kind"] == "identical" and row["eps"] == 0):
                out.append(Problem(k, "pair_kind", f"a catch trial must be 'identical' with eps 0, got "
                                                   f"{row['pair_kind']!r} at eps {row['eps']!r}"))
            cols = [c for c in CONDITION_COLUMNS if c not in ("pair_kind", "eps")]
        else:
            cols = CONDITION_COLUMNS
        for col in cols:
            if row[col] != m[col]:
                out.append(Problem(k, col, f"{row[col]!r}, but {manifest_path} has {m[col]!r} for "
                                           f"{row['stimulus_id']!r}"))
    return out


def continuation_problems(rows: list, new: dict) -> list[str]:
    """What would change if a row with the session columns of ``new`` were appended to a
    file of ``rows``: one message per :data:`SESSION_COLUMNS` column that differs."""
    if not rows:
        return []
    first = rows[0]
    return [f"column {col!r}: {new.get(col)!r} now, {first[col]!r} in the session's rows"
            for col in SESSION_COLUMNS if new.get(col) != first[col]]


def lock_filename(participant: str, exp_name: str, session: int) -> str:
    """``{participant}_{exp_name}_session{N}.lock``: the lock of one session (:func:`session_lock`)."""
    return f"{participant}_{exp_name}_session{session}.lock"


@contextlib.contextmanager
def session_lock(folder, participant: str, exp_name: str, session: int, log=None):
    """Hold the session's lock file for the block, or raise :class:`SessionLockedError`.

    ``fcntl.flock`` (exclusive, non-blocking) on :func:`lock_filename` in ``folder``:
    one session has one writer.  The kernel (or the NFS server) releases the lock when
    the process ends, however it ends, so a killed run never blocks its ``--resume``.
    The file stays (removing it could let a third run lock a new file while the second
    still holds the old one); it holds the holder's host, pid and start, for the
    refusal message.  On a filesystem that cannot lock, the run goes on and ``log``
    says that a second run would not be refused.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / lock_filename(participant, exp_name, session)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        try:
            holder = os.pread(fd, 200, 0).decode("utf-8", "replace").strip() or "another process"
        finally:
            os.close(fd)
        raise SessionLockedError(
            f"{participant} session {session} is being run already: {path} is locked by {holder}. "
            f"One session has one writer; finish or stop that run first (a run that was killed "
            f"holds no lock)") from None
    except OSError as e:
        if e.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
            os.close(fd)
            raise
        if log is not None:
            log(f"{path}: cannot be locked on this filesystem ({e.strerror}); a second run of this "
                f"session would not be refused")
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()} since "
                      f"{datetime.now().astimezone().isoformat(timespec='seconds')}\n".encode(), 0)
        yield path
    finally:
        os.close(fd)                                      # closing releases the lock


def session_files(folder, participant: str, exp_name: str) -> list[Path]:
    """This participant's session files of ``exp_name`` in ``folder``, oldest first.

    The date part must match PsychoPy's format, so that participant ``P01``
    does not pick up ``P01_x``'s files.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return []
    # result_filename() with a date pattern in place of the date.
    head, _, tail = result_filename(participant, exp_name, "\0").partition("\0")
    pat = re.compile(re.escape(head) + _FILE_DATE_RE + re.escape(tail))
    found = []
    for p in folder.iterdir():
        m = pat.fullmatch(p.name)
        if m:                               # by date, then by the -1, -2 ... of a name clash
            found.append(((m.group(1), int(m.group(2) or 0)), p))
    return [p for _, p in sorted(found)]


__all__ = ["TRIAL_TYPES", "RESPONSES", "SIDES", "FIELDS", "NAMES", "SESSION_COLUMNS", "CONDITION_COLUMNS", "TABLE",
           "HEADER", "KNOWN_HEADERS", "RENAMED", "ADDED", "header_of", "FILE_DATE", "APP_VERSION", "TORN_ADVICE", "DataFileError", "SessionLockedError",
           "SessionRead", "result_filename", "file_date", "setup_fields", "format_row", "write_rows",
           "SessionFile", "torn_tail", "holds_no_trial", "repair_torn_tail", "check_files", "read_rows",
           "manifest_problems", "continuation_problems", "lock_filename", "session_lock", "session_files"]
