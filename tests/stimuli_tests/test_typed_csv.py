"""stimuli.typed_csv: exact formatting, and reading that names file, line and column of a problem."""
import math

import numpy as np
import pytest

from stimuli.typed_csv import Column, Table, TableError, format_value, parse_value


class SampleError(TableError):
    pass


COLS = (
    Column("name", str, "a name", unique=True),
    Column("n", int, "a count"),
    Column("x", float, "a finite number"),
    Column("note", str, "optional text", required=False),
    Column("kind", str, "a | b", allowed=("a", "b")),
    Column("y", float, "any number", finite=False, required=False),
)
TABLE = Table(COLS, SampleError, "sample")
HEADER = "name,n,x,note,kind,y\n"


def _row(**kw):
    row = dict(name="r1", n=3, x=0.1 + 0.2, note=None, kind="a", y=None)
    row.update(kw)
    return row


def _write(tmp_path, text, name="s.csv"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_values_are_formatted_exactly():
    f, i, s = Column("f", float, ""), Column("i", int, ""), Column("s", str, "")
    assert format_value(0.1 + 0.2, f) == "0.30000000000000004" == repr(0.1 + 0.2)
    assert format_value(np.float64(2.5), f) == "2.5" and format_value(3, f) == "3.0"
    assert format_value(np.int64(7), i) == "7" and format_value(8.0, i) == "8" and format_value(True, i) == "1"
    assert format_value("a b", s) == "a b" and format_value(None, Column("o", str, "", required=False)) == ""
    with pytest.raises(ValueError, match="expected an integer"):
        format_value(1.5, i)
    with pytest.raises(ValueError, match="a value is required"):
        format_value("", s)
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError, match="finite"):
            format_value(bad, f)
    assert format_value(math.inf, Column("y", float, "", finite=False)) == "inf"


def test_round_trip_is_bit_exact(tmp_path):
    rows = [_row(), _row(name="r2", n=0, x=1e-300, note="NA", kind="b", y=math.inf),
            _row(name="r,3", x=-2.0, note="nan", y=math.nan)]
    text = TABLE.text(rows)
    assert text.startswith(HEADER) and '"r,3"' in text            # quoted as csv quotes it
    back = TABLE.read(_write(tmp_path, text))
    assert [r["name"] for r in back] == ["r1", "r2", "r,3"]
    assert back[0]["x"] == 0.1 + 0.2 and back[1]["x"] == 1e-300 and back[0]["n"] == 3
    assert back[0]["note"] is None and back[1]["note"] == "NA" and back[2]["note"] == "nan"  # text stays text
    assert back[0]["y"] is None and back[1]["y"] == math.inf and math.isnan(back[2]["y"])
    assert list(back[0]) == [c.name for c in COLS]
    assert TABLE.text(back) == text


@pytest.mark.parametrize("column, text, needle", [
    ("n", "1.5", "column 'n': expected an integer, got '1.5'"),
    ("x", "abc", "column 'x': expected a number, got 'abc'"),
    ("x", "nan", "column 'x': expected a finite number, got 'nan'"),
    ("x", "-inf", "column 'x': expected a finite number, got '-inf'"),
    ("x", "", "column 'x': empty, expected a finite number"),
    ("name", "", "column 'name': empty, expected a name"),
    ("kind", "c", "column 'kind': expected a or b, got 'c'"),
    ("name", "r1", "column 'name': duplicate name 'r1' (also line 2)"),
])
def test_a_bad_cell_names_file_line_and_column(tmp_path, column, text, needle):
    lines = TABLE.text([_row(), _row(name="r2")]).splitlines()
    cells = lines[2].split(",")
    cells[COLS.index(next(c for c in COLS if c.name == column))] = text
    p = _write(tmp_path, "\n".join(lines[:2] + [",".join(cells)]) + "\n")
    with pytest.raises(SampleError) as e:
        TABLE.read(p)
    assert str(e.value) == f"{p}: line 3, {needle}"        # line 1 is the header


def test_writing_names_the_line_and_column():
    with pytest.raises(SampleError, match=r"^line 3, column 'x': a value is required \(a finite number\)"):
        TABLE.text([_row(), _row(name="r2", x=None)])
    with pytest.raises(SampleError, match="^line 2: unknown column 'z'"):
        TABLE.text([_row(z=1)])
    with pytest.raises(SampleError, match="^line 3, column 'name': duplicate name 'r1'"):
        TABLE.text([_row(), _row()])
    with pytest.raises(SampleError, match="^column 'x': expected a finite number"):
        TABLE.line(_row(x=math.nan))


def test_header_problems_are_named(tmp_path):
    body = TABLE.text([_row()])[len(HEADER):]
    got = TABLE.check(_write(tmp_path, "name,n,x,note,kind,y,extra,n\n" + body))
    msgs = [str(p) for p in got.problems]
    assert msgs == ["header has unknown column(s) 'extra'", "header repeats column(s) n"] and not got.rows
    got = TABLE.check(_write(tmp_path, "name,n,note,kind,y\n" + body))
    assert str(got.problems[0]) == "header lacks column(s) x"
    got = TABLE.check(_write(tmp_path, "n,name,x,note,kind,y\n" + body))
    assert "column 1 'n' where the sample has 'name'" in str(got.problems[0])
    # a contract that allows other columns and any order reads by name
    loose = Table(COLS, SampleError, extra_columns=True, ordered=False)
    p = _write(tmp_path, "extra,y,kind,note,x,n,name\nE,,a,,2.5,4,r9\n")
    assert loose.read(p) == [dict(name="r9", n=4, x=2.5, note=None, kind="a", y=None)]


def test_field_counts_blank_lines_and_file_problems(tmp_path):
    good = TABLE.text([_row()])[len(HEADER):]
    short = _write(tmp_path, HEADER + good + "r2,3,1.0,,a\n")      # one field short: not padded
    with pytest.raises(SampleError, match=r"line 3: 5 fields, expected 6"):
        TABLE.read(short)
    long = _write(tmp_path, HEADER + good + "r2,3,1.0,,a,,7\n")
    with pytest.raises(SampleError, match=r"line 3: 7 fields, expected 6"):
        TABLE.read(long)
    blank = _write(tmp_path, HEADER + good + "\n" + "r2,x,1.0,,a,\n")
    with pytest.raises(SampleError, match=r"line 4, column 'n'"):  # the blank line keeps its number
        TABLE.read(blank)
    assert [r["name"] for r in TABLE.read(_write(tmp_path, HEADER + good + "\n\n"))] == ["r1"]
    assert [str(p) for p in TABLE.check(_write(tmp_path, "")).problems] == ["empty file, expected a header row"]
    (tmp_path / "bin.csv").write_bytes(HEADER.encode() + b"\xff\n")
    assert "not UTF-8 text" in str(TABLE.check(tmp_path / "bin.csv").problems[0])
    assert "cannot read sample" in str(TABLE.check(tmp_path / "none.csv").problems[0])
    assert TABLE.check(_write(tmp_path, HEADER)).ok and TABLE.read(tmp_path / "s.csv") == []


def test_row_rule_and_all_problems_collected(tmp_path):
    def rule(row):
        if row["x"] < 0:
            yield "x", f"expected a number >= 0, got {row['x']!r}"
    t = Table(COLS, SampleError, rule=rule)
    p = _write(tmp_path, t.text([_row(), _row(name="r2", x=-1.0), _row(name="r3")]).replace(",a,", ",c,", 1)
               .replace("r3,3", "r3,z"))
    got = t.check(p)
    assert [str(q) for q in got.problems] == ["line 2, column 'kind': expected a or b, got 'c'",
                                              "line 3, column 'x': expected a number >= 0, got -1.0",
                                              "line 4, column 'n': expected an integer, got 'z'"]
    assert got.rows == [] and got.lines == []


def test_many_files_read_together_as_one_by_one(tmp_path):
    """check_many reads quote-free files in one pandas call; the results are those of check."""
    texts = [TABLE.text([_row(), _row(name="r2", note="x")]),
             TABLE.text([_row(name="a,b")]),                                  # quoted: read alone
             HEADER + "r1,1.5,1.0,,a,\n\n",                                    # a bad cell after a good file
             "name,n\nr1,2\n",                                                 # a narrower file in the batch
             TABLE.text([_row()]) + "r2,3,1.0\n",                              # a short row
             HEADER]
    paths = [_write(tmp_path, t, f"f{i}.csv") for i, t in enumerate(texts)]
    together = TABLE.check_many(paths)
    alone = [TABLE.check(p) for p in paths]
    assert [(g.rows, g.lines, [str(q) for q in g.problems]) for g in together] == \
           [(g.rows, g.lines, [str(q) for q in g.problems]) for g in alone]
    assert [g.ok for g in together] == [True, True, False, False, False, True]
    wide = _write(tmp_path, HEADER.rstrip("\n") + ",more\n" + "r1,3,1.0,,a,,m\n", "wide.csv")  # forces the fallback
    assert [str(q) for q in TABLE.check_many([paths[0], wide])[1].problems] == \
           ["header has unknown column(s) 'more'"]


def test_line_numbers_are_the_files_own(tmp_path):
    """One numbering: the file's line (header = line 1), also after a quoted cell with a line break."""
    text = HEADER + 'r1,3,1.0,"two\nlines",a,\n' + "r2,3,1.0,,c,\n"
    got = TABLE.check(_write(tmp_path, text))
    assert [str(q) for q in got.problems] == ["line 4, column 'kind': expected a or b, got 'c'"]
    assert got.lines == [2]
    p = _write(tmp_path, TABLE.text([_row(), _row(name="r2")]).replace("r2,3", "r2,x"))
    assert "line 3, column 'n'" in str(TABLE.check(p).problems[0])
    assert p.read_text().splitlines()[3 - 1].startswith("r2,x")           # line 3 is that line


@pytest.mark.parametrize("header, needle", [
    ("\ufeff" + HEADER, "header has unknown column(s) '\\ufeffname' (a byte-order mark before 'name'"),
    (HEADER.rstrip("\n") + ",,\n", "header has unknown column(s) '' (2 empty column name(s) at the end of the "
                                   "header: trailing commas"),
    (HEADER.replace("x,", " x,"), "header has unknown column(s) ' x' (spaces around 'x')"),
])
def test_invisible_header_names_are_shown_and_explained(tmp_path, header, needle):
    body = TABLE.text([_row()])[len(HEADER):]
    if header.endswith(",,\n"):
        body = body.replace("\n", ",,\n")
    got = TABLE.check(_write(tmp_path, header + body))
    msgs = [str(q) for q in got.problems]
    assert any(needle in m for m in msgs), msgs
    assert not any("repeats" in m for m in msgs)                  # two empty names are not "repeated"
    good = _write(tmp_path, TABLE.text([_row()]), "good.csv")
    batch = TABLE.check_many([good, tmp_path / "s.csv"])[1]      # the same inside a batch as alone
    assert [str(q) for q in batch.problems] == msgs


def test_parse_value_is_pythons_own_conversion():
    assert parse_value("1e3", Column("x", float, "")) == 1000.0
    assert parse_value(" 7", Column("n", int, "")) == 7                 # int() accepts spaces, as before
    assert parse_value("0", Column("t", int, "", allowed=(0, 1))) == 0
    with pytest.raises(ValueError, match="expected 0 or 1, got 2"):
        parse_value("2", Column("t", int, "", allowed=(0, 1)))
    with pytest.raises(ValueError, match="expected one of a, b, c, got 'd'"):
        parse_value("d", Column("k", str, "", allowed=("a", "b", "c")))


def test_added_columns_read_files_written_before_them(tmp_path):
    """``added``: the last columns may be missing (all of them) from a file written before them;
    their cells then hold the declared value, and such a file is appended to in its own layout."""
    cols = (Column("a", int, "a"), Column("b", str, "b"), Column("kind", str, "kind", allowed=("x", "y")))
    t = Table(cols, TableError, "test file", added={"kind": "x"})
    assert t.old_headers == ("a,b\n",) and t.names_before_added == ("a", "b")
    old = tmp_path / "old.csv"
    old.write_text("a,b\n1,p\n" + t.line_before_added({"a": 2, "b": "q"}))
    assert t.read(old) == [{"a": 1, "b": "p", "kind": "x"}, {"a": 2, "b": "q", "kind": "x"}]
    new = tmp_path / "new.csv"
    new.write_text(t.text([{"a": 1, "b": "p", "kind": "y"}]))
    assert t.read(new) == [{"a": 1, "b": "p", "kind": "y"}]
    for header in ("a,kind\n", "b,a\n"):                    # another column missing, or another order
        bad = tmp_path / "bad.csv"
        bad.write_text(header + "1,x\n")
        with pytest.raises(TableError):
            t.read(bad)
    with pytest.raises(ValueError, match="last columns"):
        Table(cols, TableError, added={"a": 0})
