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
  name itself survives a power cut) before the next trial starts;
* on ``--resume`` repairs a torn last line (a write cut short): the partial
  bytes are moved to a sidecar file ``NAME.csv.torn-TIME`` and logged, the
  file is cut back to its last complete line, and appending continues
  (:func:`repair_torn_tail`).

A generator that has a whole session at once (``analysis.synthetic``) writes the
same lines with :func:`write_rows`.  :func:`read_rows` (the runner) and
:func:`check_files` (the analysis, every problem collected) read them back.

Pure I/O: importing it pulls in neither PsychoPy nor a renderer (pandas only when
a file is read).
"""
from __future__ import annotations

import os
import platform
import re
from datetime import datetime
from pathlib import Path
from typing import Iterable, Sequence

from stimuli.files import atomic_write_text
from stimuli.typed_csv import Column, Read, Table, TableError

from experiment.config import DisplaySection, TimingSection

TRIAL_TYPES = ("main", "catch", "practice")
RESPONSES = ("yes", "no")
SIDES = ("left", "right")

#: Columns of a session file, in order.  ``required=False`` fields may be empty.
FIELDS: tuple[Column, ...] = (
    Column("exp_name", str, "experiment name from the config ([experiment] name)"),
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
)
NAMES = tuple(f.name for f in FIELDS)


class DataFileError(TableError):
    """A session file that cannot be used; the message names the file, row and column."""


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
TABLE = Table(FIELDS, DataFileError, "session file", rule=_rules)
HEADER = TABLE.header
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


def setup_fields(display: DisplaySection, timing: TimingSection, psychopy_version: str | None = None) -> dict:
    """The columns that record the configured display, protocol and software of a session
    (the same in each of its rows): what the runner and every simulator write."""
    d = display
    return dict(screen_width_px=d.width_px, screen_height_px=d.height_px, refresh_hz=d.refresh_hz, gamma=d.gamma,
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


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


class SessionFile:
    """An open session file, appended one fsynced row at a time."""

    def __init__(self, path: Path, fd: int, durable: bool = True):
        self.path, self._fd, self.durable = Path(path), fd, durable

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
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | getattr(os, "O_BINARY", 0))
        return cls(path, fd, durable)

    def append(self, row: dict) -> None:
        """Write one complete row; it is on disk when this returns (``durable``)."""
        line = format_row(row).encode("utf-8")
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


def repair_torn_tail(path, log=None) -> Path | None:
    """Cut a torn last line off ``path`` into a sidecar file; return the sidecar or None.

    A line is torn when the file does not end with a newline (a ``write`` cut
    short), or when its last line does not parse as a complete row (a power cut
    can leave NUL bytes).  Only the last line can be torn: each row is fsynced
    before the next is written.  A broken line further up is not ours to fix
    and raises :class:`DataFileError`.
    """
    path = Path(path)
    data = path.read_bytes()
    if not data.startswith(HEADER.encode()):
        raise DataFileError(f"{path}: line 1 is not the session-file header; not a file of this runner "
                            f"(or from another version of experiment/session_file.py)")
    body = data[len(HEADER):]
    cut = len(data)
    if body and not body.endswith(b"\n"):
        cut = len(HEADER) + body.rfind(b"\n") + 1
    else:
        lines = body.splitlines(keepends=True)
        if lines and not _parses(lines[-1]):
            cut = len(data) - len(lines[-1])
    if cut == len(data):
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
        log(f"{path}: torn last line ({len(data) - cut} bytes) moved to {sidecar.name}")
    return sidecar


def _parses(line: bytes) -> bool:
    """Whether ``line`` (with its newline) is one complete, valid row."""
    try:
        text = line.decode("utf-8")
    except UnicodeDecodeError:
        return False
    if not text.strip():                  # a blank last line is cut as well
        return False
    got = TABLE.check_text(HEADER + text)
    return got.ok and len(got.rows) == 1


def read_rows(path) -> list[dict]:
    """The typed rows of a session file; an error names the file, row and column."""
    return TABLE.read(path)


def check_files(paths: Sequence) -> list[Read]:
    """Read and validate session files, every problem of each collected (rows 1-based)."""
    return TABLE.check_many(paths)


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


__all__ = ["TRIAL_TYPES", "RESPONSES", "SIDES", "FIELDS", "NAMES", "TABLE", "HEADER", "FILE_DATE", "APP_VERSION",
           "DataFileError", "result_filename", "file_date", "setup_fields", "format_row", "write_rows",
           "SessionFile", "repair_torn_tail", "read_rows", "check_files", "session_files"]
