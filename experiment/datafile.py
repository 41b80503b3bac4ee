"""Session files that survive a kill: one complete, fsynced CSV line per trial.

PsychoPy's ExperimentHandler writes its data only at exit, so a crash, a
kill -9 or a power cut during the paper's 40-minute sessions (Section 6) would
lose every answer.  This writer instead

* creates the file exclusively (``O_EXCL``): an existing file is never
  overwritten; a clash of names gets a new name, never the old file;
* writes the header, then each trial as one ``write`` of one complete line,
  followed by ``fsync`` of the file (and, once, of its folder, so the new
  name itself survives a power cut) before the next trial starts;
* on ``--resume`` repairs a torn last line (a write cut short): the partial
  bytes are moved to a sidecar file ``NAME.csv.torn-TIME`` and logged, the
  file is cut back to its last complete line, and appending continues.

The columns are :data:`experiment.records.FIELDS`, the contract with the
analysis.  Pure I/O: no PsychoPy.
"""
from __future__ import annotations

import csv
import io
import math
import os
import re
from datetime import datetime
from pathlib import Path

from experiment.records import FIELDS, NAMES, result_filename

_BY_NAME = {f.name: f for f in FIELDS}
HEADER = ",".join(NAMES) + "\n"
#: PsychoPy's data.getDateStr() format, used in the file name.
FILE_DATE = "%Y-%m-%d_%Hh%M.%S.%f"
_FILE_DATE_RE = r"(\d{4}-\d\d-\d\d_\d\dh\d\d\.\d\d\.\d{3})(?:-(\d+))?"


class DataFileError(ValueError):
    """A session file that cannot be used; the message names the file and line."""


def file_date(now: datetime) -> str:
    """``2026-05-01_14h30.12.345``: PsychoPy's date string (milliseconds)."""
    return now.strftime(FILE_DATE)[:-3]


def format_value(value, name: str) -> str:
    f = _BY_NAME[name]
    if value is None or value == "":
        if f.required:
            raise DataFileError(f"field {name!r}: a value is required ({f.doc})")
        return ""
    if f.type is float:
        v = float(value)
        if not math.isfinite(v):
            raise DataFileError(f"field {name!r}: expected a finite number, got {value!r}")
        return repr(v)
    if f.type is int:
        if isinstance(value, float) and not value.is_integer():
            raise DataFileError(f"field {name!r}: expected an integer, got {value!r}")
        return str(int(value))
    return str(value)


def format_row(row: dict) -> str:
    """One complete CSV line (with its newline) of a session-file row."""
    unknown = sorted(set(row) - set(NAMES))
    if unknown:
        raise DataFileError(f"unknown field {unknown[0]!r}")
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([format_value(row.get(n), n) for n in NAMES])
    return buf.getvalue()


def parse_row(values: list[str], where: str) -> dict:
    if len(values) != len(NAMES):
        raise DataFileError(f"{where}: {len(values)} fields, expected {len(NAMES)}")
    out = {}
    for name, text in zip(NAMES, values):
        f = _BY_NAME[name]
        if text == "":
            if f.required:
                raise DataFileError(f"{where}, field {name!r}: empty, expected {f.doc}")
            out[name] = None
            continue
        try:
            out[name] = f.type(text) if f.type is not str else text
        except ValueError:
            raise DataFileError(f"{where}, field {name!r}: cannot read {text!r} as "
                                f"{'an integer' if f.type is int else 'a number'}") from None
    return out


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
                            f"(or from another version of experiment/records.py)")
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
    try:
        values = next(csv.reader([line.decode("utf-8").rstrip("\r\n")]))
        parse_row(values, "")
        return True
    except (UnicodeDecodeError, DataFileError, StopIteration, csv.Error):
        return False


def read_rows(path) -> list[dict]:
    """The typed rows of a session file; errors name the file and line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise DataFileError(f"{path}: not UTF-8 text ({e.reason} at byte {e.start})") from None
    if not text.startswith(HEADER):
        raise DataFileError(f"{path}: line 1 is not the session-file header")
    rows = []
    reader = csv.reader(io.StringIO(text[len(HEADER):]))
    for k, values in enumerate(reader, start=2):
        if values:
            rows.append(parse_row(values, f"{path}: line {k}"))
    return rows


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
