"""One typed CSV: declared columns, written exactly, read through pandas and then validated.

The project's three CSV contracts each declare their columns once and hand them to a
:class:`Table` of this module: the stimuli manifest (:mod:`stimuli.manifest`), the
session file (:mod:`experiment.session_file`) and the model predictions
(:mod:`experiment.predictions_file`); see docs/architecture.md, "File contracts".

Writing (:meth:`Table.line`, :meth:`Table.text`) formats each value by its column's
type: a float as ``repr(float(v))`` (the shortest text that reads back as the same
float, so a file round-trips bit for bit), an int as ``str(int(v))``, a string as
``str(v)``, ``None`` or ``""`` as the empty cell; lines end in ``"\\n"`` and are
quoted as :mod:`csv` quotes them.  The writer checks types, required cells and
finite numbers only, never allowed values or row rules, so that a running session
is never stopped by a rule the reader enforces (the reader then names the row).

Reading (:meth:`Table.read`, :meth:`Table.check`, :meth:`Table.check_many`) goes
through :func:`pandas.read_csv` with ``dtype=str`` and ``keep_default_na=False``:
nothing is converted or taken for missing behind our back ("NA", "nan" and "" stay
text), and the header is read as a row (``header=None``) so that a repeated column
name is seen rather than renamed.  pandas' Python engine leaves NaN where a row is
short of fields, so a short row is refused instead of being padded with empty
cells; blank lines are kept as rows (``skip_blank_lines=False``) so that line numbers
stay those of the file.  Then each cell is converted by Python's own ``int`` or
``float`` (exactly what the writer's text reads back as) and checked against its
column.  Every problem names the file, the line and the column:
``FILE: line L, column 'NAME': what is wrong``.

Lines are the file's own line numbers (the header is line 1, so the first data row
is line 2): what an editor, ``sed -n Lp`` and a spreadsheet's row numbers show.
Every message that points into a CSV file, here or in a contract built on this
module, is written by :class:`Problem` (or :func:`where`), so that the runner, the
analysis and the stimuli commands number the same line alike.  A record that spans
lines (a quoted cell with a line break) is numbered by its first line.

A header cell that is no column of the contract is shown quoted (``repr``), with
what it most likely is: a byte-order mark (a spreadsheet's "CSV UTF-8"), an empty
name (trailing commas), or spaces around a name.
"""
from __future__ import annotations

import csv
import io
import logging
import math
import re
from collections import Counter
from dataclasses import dataclass, field
from itertools import dropwhile
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

from stimuli.errors import UserError

#: The cell types a column may have.
TYPES = (str, int, float)


class TableError(UserError):
    """A CSV file that does not follow its contract; the message names file, row and column."""


@dataclass(frozen=True)
class Column:
    """One column of a typed CSV.

    Parameters
    ----------
    name : str
        The header name.
    type : type
        ``str``, ``int`` or ``float``: what a cell is read as.
    doc : str
        What the column holds (shown when a required cell is empty).
    required : bool
        Whether a cell may be empty (read back as ``None``).
    allowed : tuple
        The only values allowed (after conversion), checked on reading; empty: any.
    finite : bool
        For floats: NaN and ±inf are refused (on writing and reading).
    unique : bool
        No two rows of a file have the same value (checked by :meth:`Table.text` and on reading).
    """

    name: str
    type: type
    doc: str
    required: bool = True
    allowed: tuple = ()
    finite: bool = True
    unique: bool = False

    def __post_init__(self):
        if self.type not in TYPES:
            raise TypeError(f"column {self.name!r}: type must be str, int or float, not {self.type!r}")


def _choices(values) -> str:
    names = [str(v) for v in values]
    return " or ".join(names) if len(names) == 2 else "one of " + ", ".join(names)


def format_value(value, column: Column) -> str:
    """The text of one cell; raises ValueError (without the column's name) for a value the
    column cannot hold."""
    if value is None or (isinstance(value, str) and value == ""):
        if column.required:
            raise ValueError(f"a value is required ({column.doc})")
        return ""
    if column.type is float:
        v = float(value)
        if column.finite and not math.isfinite(v):
            raise ValueError(f"expected a finite number, got {value!r}")
        return repr(v)
    if column.type is int:
        if isinstance(value, float) and not value.is_integer():
            raise ValueError(f"expected an integer, got {value!r}")
        return str(int(value))
    return str(value)


def parse_value(text: str, column: Column):
    """The typed value of one cell's text (``None`` for an empty optional cell); raises
    ValueError (without the column's name) for a text the column refuses."""
    if text == "":
        if column.required:
            raise ValueError(f"empty, expected {column.doc}")
        return None
    if column.type is str:
        v = text
    else:
        try:
            v = column.type(text)
        except ValueError:
            kind = "an integer" if column.type is int else "a number"
            raise ValueError(f"expected {kind}, got {text!r}") from None
        if column.type is float and column.finite and not math.isfinite(v):
            raise ValueError(f"expected a finite number, got {text!r}")
    if column.allowed and v not in column.allowed:
        raise ValueError(f"expected {_choices(column.allowed)}, got {v!r}")
    return v


def where(line: int | None = None, column: str | None = None) -> str:
    """``line L, column 'NAME'`` (either part may be absent): the one way a message
    points into a CSV file (``line`` is the file's line number, the header is line 1)."""
    return ", ".join(([f"line {line}"] if line is not None else [])
                     + ([f"column {column!r}"] if column is not None else []))


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a file: its line (the header is line 1) and column where it has them."""

    line: int | None
    column: str | None
    message: str

    def __str__(self) -> str:
        at = where(self.line, self.column)
        return f"{at}: {self.message}" if at else self.message


@dataclass
class Read:
    """What reading one file found: its valid rows (typed dicts in column order), the
    line number of each in the file, and every problem."""

    path: Path | None
    rows: list = field(default_factory=list)
    lines: list = field(default_factory=list)
    problems: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


#: A row rule: the typed row → (column, message) of each problem beyond the cells' own checks.
RowRule = Callable[[dict], Iterable[tuple]]
_FIELDS_ERROR = re.compile(r"Expected (\d+) fields in line (\d+), saw (\d+)")


class Table:
    """A typed CSV contract: its columns in file order, and how its files are checked.

    Parameters
    ----------
    columns : sequence of Column
        In file order.
    error : type
        The :class:`TableError` subclass that :meth:`read` and the writers raise.
    what : str
        What a file is called in messages ("manifest", "session file").
    extra_columns : bool
        Whether a file may have columns besides ``columns`` (ignored on reading).
    ordered : bool
        Whether the header must list the columns in their order (needed where a writer
        appends lines to an existing file).
    rule : callable, optional
        The row rules beyond each cell's own (ranges, one column depending on another),
        checked on reading for rows whose cells are valid.
    renamed : mapping, optional
        ``{old name: column name}``: a header that still uses a column's old name is read
        as if it had the new one, so files written before a rename stay readable.
    added : mapping, optional
        ``{column name: value}`` for the last columns of ``columns``, added since files were
        first written: a header without them (all of them, at its end) is read with each
        such cell holding ``value``, so files written before the addition stay readable.
    """

    def __init__(self, columns: Sequence[Column], error: type = TableError, what: str = "file", *,
                 extra_columns: bool = False, ordered: bool = True, rule: RowRule | None = None,
                 renamed: Mapping[str, str] | None = None, added: Mapping[str, object] | None = None):
        self.columns = tuple(columns)
        self.names = tuple(c.name for c in self.columns)
        dup = [n for n, k in Counter(self.names).items() if k > 1]
        if dup:
            raise ValueError(f"column {dup[0]!r} declared twice")
        self.by_name = {c.name: c for c in self.columns}
        self.error, self.what = error, what
        self.extra_columns, self.ordered, self.rule = extra_columns, ordered, rule
        self.renamed = dict(renamed or {})
        bad = [new for new in self.renamed.values() if new not in self.by_name]
        if bad:
            raise ValueError(f"renamed to {bad[0]!r}, which is no column")
        self.added = dict(added or {})
        if tuple(self.added) != self.names[len(self.names) - len(self.added):]:
            raise ValueError(f"added columns {list(self.added)} must be the last columns, in order")
        #: The names of a file written before the added columns.
        self.names_before_added = self.names[:len(self.names) - len(self.added)]
        #: The header line, with its newline.
        self.header = _csv_line(self.names)
        #: The header lines of files written before a rename or an addition.
        old = {new: old for old, new in self.renamed.items()}
        heads = [_csv_line([old.get(n, n) for n in self.names])] if self.renamed else []
        if self.added:
            heads += [_csv_line(self.names_before_added)]
            if self.renamed:
                heads += [_csv_line([old.get(n, n) for n in self.names_before_added])]
        self.old_headers = tuple(heads)

    # ------------------------------------------------------------------ writing

    def cells(self, row: Mapping, lineno: int | None = None) -> list[str]:
        """The cell texts of ``row`` (a dict by column name; absent columns are empty);
        ``lineno`` is its line in the file, for messages."""
        unknown = sorted(set(row) - set(self.names))
        if unknown:
            raise self.error(str(Problem(lineno, None, f"unknown column {unknown[0]!r}")))
        out = []
        for c in self.columns:
            try:
                out.append(format_value(row.get(c.name), c))
            except ValueError as e:
                raise self.error(str(Problem(lineno, c.name, str(e)))) from None
        return out

    def line(self, row: Mapping, lineno: int | None = None) -> str:
        """One complete CSV line of ``row``, with its newline."""
        return _csv_line(self.cells(row, lineno))

    def line_before_added(self, row: Mapping, lineno: int | None = None) -> str:
        """The line of ``row`` in a file written before the ``added`` columns (for appending to one)."""
        return _csv_line(self.cells(dict(row, **self.added), lineno)[:len(self.names_before_added)])

    def text(self, rows: Iterable[Mapping]) -> str:
        """The whole file of ``rows``: the header, then one line per row."""
        lines = [self.header]
        seen = {c.name: {} for c in self.columns if c.unique}
        for k, row in enumerate(rows, start=2):        # line 1 is the header
            lines.append(self.line(row, k))
            for name, first in seen.items():
                v = row.get(name)
                if v in first:
                    raise self.error(str(Problem(k, name, f"duplicate {name} {v!r} (also line {first[v]})")))
                first[v] = k
        return "".join(lines)

    # ------------------------------------------------------------------ reading

    def read(self, path) -> list[dict]:
        """The typed rows of ``path``; raises :attr:`error` naming the file, row and column
        of the first problem."""
        got = self.check(path)
        if got.problems:
            raise self.error(f"{got.path}: {got.problems[0]}")
        return got.rows

    def check(self, path) -> Read:
        """Read and validate one file, collecting every problem."""
        return self.check_many([path])[0]

    def check_many(self, paths: Sequence, data: Sequence | None = None) -> list[Read]:
        """:meth:`check` of each file; files without quotes are tokenised by one pandas call
        (a pandas call costs milliseconds, and an analysis reads thousands of small files).

        ``data`` (optional) holds the bytes of each file where the caller has read them
        already (``None``: read here), so that a contract with rules of its own on the raw
        bytes reads each file once."""
        reads = [Read(Path(p)) for p in paths]
        texts = [None] * len(reads)
        for i, got in enumerate(reads):
            try:
                raw = data[i] if data is not None and data[i] is not None else got.path.read_bytes()
            except OSError as e:
                got.problems.append(Problem(None, None, f"cannot read {self.what} ({e.strerror})"))
                continue
            try:
                texts[i] = raw.decode("utf-8")
            except UnicodeDecodeError as e:
                got.problems.append(Problem(None, None, f"not UTF-8 text ({e.reason} at byte {e.start})"))
        for got, text, records in zip(reads, texts, _tokenize(texts)):
            if records is not None:
                self._validate(records, got, _record_lines(text))
        return reads

    def check_text(self, text: str, path=None) -> Read:
        """:meth:`check` of a file's text (``path`` is only its name in messages)."""
        got = Read(Path(path) if path is not None else None)
        self._validate(_tokenize([text])[0], got, _record_lines(text))
        return got

    def _check_header(self, header: list) -> list[Problem]:
        names = self.names_before_added if self.added and tuple(header) == self.names_before_added else self.names
        missing = [n for n in names if n not in header]
        unknown = [] if self.extra_columns else [h for h in header if h not in self.by_name]
        dup = [n for n, k in Counter(header).items() if k > 1 and n not in unknown]
        out = []
        if missing:
            out.append(Problem(None, None, f"header lacks column(s) {', '.join(missing)}"))
        if unknown:
            out.append(Problem(None, None, f"header has unknown column(s) {_unknown_names(unknown, header, self.names)}"))
        if dup:
            out.append(Problem(None, None, f"header repeats column(s) {', '.join(dup)}"))
        if not out and self.ordered and tuple(header) != names:
            j = next(j for j, (h, n) in enumerate(zip(header, names)) if h != n)
            out.append(Problem(None, None, f"header has column {j + 1} {header[j]!r} where the {self.what} "
                                           f"has {names[j]!r} (the columns are in another order)"))
        return out

    def _validate(self, records, got: Read, starts=None) -> None:
        """Check the tokenised ``records`` (columns of cells, record 0 the header; see
        :func:`_tokenize`) into ``got``; ``starts[k]`` is the first line of record ``k``
        (``None``: record ``k`` is line ``k + 1``, a file without quoted line breaks)."""
        def line(k: int) -> int:
            return starts[k] if starts is not None and k < len(starts) else k + 1

        if isinstance(records, Problem):
            got.problems.append(records)
            return
        problem = None
        if isinstance(records, tuple):                   # the header, then a record that cannot be read
            records, problem = records
            if problem.line is not None:                 # _tokenize_one numbers by record
                problem = Problem(line(problem.line), problem.column, problem.message)
        width = len(records)
        n_rec = len(records[0]) if width else 0
        if n_rec == 0:
            got.problems.append(Problem(None, None, "empty file, expected a header row"))
            return
        header = [records[j][0] for j in range(width)]
        while header and header[-1] is None:            # a shorter header than another file's in the batch
            header.pop()
        header = [self.renamed.get(h, h) if h not in self.by_name else h for h in header]
        header_problems = self._check_header(header)
        if header_problems or problem:
            got.problems.extend(header_problems or [problem])
            return
        h = len(header)
        by_row = {}                                      # record → its problems
        valid = []                                       # records whose fields are complete
        last, beyond = records[h - 1], records[h] if h < width else None
        for k in range(1, n_rec):
            if last[k] is not None and (beyond is None or beyond[k] is None):
                valid.append(k)
                continue
            n = next((j for j in range(width) if records[j][k] is None), width)
            if n == 0:
                continue                                  # a blank line
            by_row[k] = [Problem(line(k), None, f"{n} fields, expected {h}")]
        typed = []                                        # per column, the values of the valid records
        for c in self.columns:
            if c.name not in header:                      # an added column (checked by _check_header)
                typed.append([self.added[c.name]] * len(valid))
                continue
            cells = records[header.index(c.name)]
            values, bad = _parse_column([cells[k] for k in valid], c)
            for i, msg in bad:
                by_row.setdefault(valid[i], []).append(Problem(line(valid[i]), c.name, msg))
            typed.append(values)
        seen = {c.name: {} for c in self.columns if c.unique}
        for k, values in zip(valid, zip(*typed)):
            if k in by_row:                               # a cell of this row is bad
                continue
            row = dict(zip(self.names, values))
            bad = [Problem(line(k), col, msg) for col, msg in (self.rule(row) if self.rule else ())]
            for name, first in seen.items():
                v = row[name]
                if v in first:
                    bad.append(Problem(line(k), name, f"duplicate {name} {v!r} (also line {first[v]})"))
                else:
                    first[v] = line(k)
            if bad:
                by_row[k] = bad
            else:
                got.rows.append(row)
                got.lines.append(line(k))
        for k in sorted(by_row):
            got.problems.extend(by_row[k])


def _parse_column(texts: list, column: Column) -> tuple[list, list]:
    """:func:`parse_value` of each text: (values, [(index, message) of each bad text]).

    A whole column is converted at once where it can be (thousands of files of
    thousands of cells); a column with a bad cell goes cell by cell for the messages."""
    t = column.type
    try:
        if t is str:
            values = [s or None for s in texts]
        else:
            values = [t(s) if s else None for s in texts]
        ok = (not column.required or None not in values) and (
            t is not float or not column.finite or all(v is None or math.isfinite(v) for v in values)) and (
            not column.allowed or {v for v in values if v is not None} <= set(column.allowed))
    except ValueError:
        ok = False
    if ok:
        return values, []
    values, bad = [], []
    for i, s in enumerate(texts):
        try:
            values.append(parse_value(s, column))
        except ValueError as e:
            values.append(None)
            bad.append((i, str(e)))
    return values, bad


def _unknown_names(unknown: list, header: list, names: Sequence) -> str:
    """The unknown header cells, each quoted (so that an invisible character shows), with
    what it most likely is where that can be told."""
    trailing = len(header) - len(list(dropwhile(lambda h: h == "", reversed(header))))
    out = []
    for h in dict.fromkeys(unknown):                    # several trailing commas: said once
        if h.startswith("\ufeff"):
            hint = (f"a byte-order mark before {h[1:]!r}: the file was saved as UTF-8 with a BOM, as a "
                    f"spreadsheet's 'CSV UTF-8' does, which may also have rewritten numbers; use the "
                    f"file as written, or save it as plain UTF-8")
        elif h == "" and trailing:
            hint = (f"{trailing} empty column name(s) at the end of the header: trailing commas, as a "
                    f"spreadsheet leaves after empty columns; delete them")
        elif h == "":
            hint = "an empty column name: two commas in a row"
        elif h.strip() in names:
            hint = f"spaces around {h.strip()!r}"
        else:
            hint = None
        out.append(f"{h!r} ({hint})" if hint else repr(h))
    return ", ".join(out)


def _record_lines(text: str | None) -> list | None:
    """The first line of each record of ``text``, or None where each record is one line
    (no quotes and no carriage returns: the case :func:`_tokenize` reads in one batch)."""
    if text is None or ('"' not in text and "\r" not in text):
        return None
    reader = csv.reader(io.StringIO(text, newline=""))
    starts, done = [], 0
    try:
        for _ in reader:
            starts.append(done + 1)
            done = reader.line_num
    except csv.Error:                                     # unreadable from here on: pandas says where
        pass
    return starts


def _csv_line(cells) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(cells)
    return buf.getvalue()


def _pandas():
    """pandas, imported on first use (it is heavy); its numexpr start-up note is not ours to log."""
    logging.getLogger("numexpr").setLevel(logging.WARNING)
    import pandas as pd
    return pd


def _read_csv(text: str, nrows: int | None = None) -> list:
    """The records of ``text`` as columns of cells (``None`` where a record is short)."""
    pd = _pandas()
    df = pd.read_csv(io.StringIO(text), header=None, dtype=str, keep_default_na=False,
                     skip_blank_lines=False, engine="python", nrows=nrows)
    return [[v if isinstance(v, str) else None for v in df[j].tolist()] for j in df.columns]


def _tokenize_one(text: str):
    """The records of one text, or a :class:`Problem`, or (the header record alone, a Problem)
    when a later record cannot be read: the header is still checked first."""
    pd = _pandas()
    if not text.strip():
        return Problem(None, None, "empty file, expected a header row")
    try:
        return _read_csv(text)
    except pd.errors.EmptyDataError:
        return Problem(None, None, "empty file, expected a header row")
    except pd.errors.ParserError as e:
        m = _FIELDS_ERROR.search(str(e))
        if m:                        # pandas counts records from 1 (the header): record index + 1
            problem = Problem(int(m.group(2)) - 1, None, f"{m.group(3)} fields, expected {m.group(1)}")
        else:
            problem = Problem(None, None, f"not a valid CSV file ({e})")
    try:
        return _read_csv(text, nrows=1), problem
    except (pd.errors.ParserError, pd.errors.EmptyDataError):
        return problem


def _tokenize(texts: list) -> list:
    """Per text: its records (columns of cells), a :class:`Problem`, (the header record, a
    Problem), or ``None`` for ``None``.

    Texts without quotes or carriage returns have one record per line, so they are read
    together by one pandas call and split by their line counts; the rest (and all of them
    when the joint read fails, e.g. on a row with too many fields) are read one by one."""
    out = [None] * len(texts)
    simple = [i for i, t in enumerate(texts) if t is not None and t.strip() and '"' not in t and "\r" not in t]
    if len(simple) > 1:
        counts = [texts[i].count("\n") + (not texts[i].endswith("\n")) for i in simple]
        joined = "".join(texts[i] if texts[i].endswith("\n") else texts[i] + "\n" for i in simple)
        try:
            cols = _read_csv(joined)
        except Exception:                                 # noqa: BLE001 - read each alone for the message
            cols = None
        if cols is not None and len(cols[0]) == sum(counts):
            start = 0
            for i, n in zip(simple, counts):
                part = [c[start:start + n] for c in cols]
                while len(part) > 1 and all(v is None for v in part[-1]):
                    part.pop()                            # columns only a wider file of the batch has
                out[i] = part
                start += n
    for i, t in enumerate(texts):
        if t is not None and out[i] is None:
            out[i] = _tokenize_one(t)
        # pandas drops a byte-order mark at the start of its input, but not inside a batch: put
        # it back, so that a file reads the same alone and in a batch and the header check sees it
        rec = out[i][0] if isinstance(out[i], tuple) else out[i]
        if t is not None and t.startswith("\ufeff") and isinstance(rec, list) and rec and rec[0] \
                and rec[0][0] is not None and not rec[0][0].startswith("\ufeff"):
            rec[0][0] = "\ufeff" + rec[0][0]
    return out


__all__ = ["TableError", "Column", "Problem", "Read", "Table", "format_value", "parse_value", "where", "TYPES"]
