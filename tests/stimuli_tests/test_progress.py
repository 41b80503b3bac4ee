"""Progress bars on a terminal, whole log lines elsewhere (stimuli.progress)."""
import ast
import io
import logging
from pathlib import Path

import pytest

from stimuli import progress

ROOT = Path(__file__).resolve().parents[2]


class _Tty(io.StringIO):
    def isatty(self):
        return True


@pytest.fixture
def restore_logging():
    """A root logger without handlers (as in a command's process), restored afterwards.

    pytest adds its capture handlers around the test call, after the fixtures, so
    they are taken off here at the test's first use of the root logger."""
    root = logging.getLogger()
    saved = {"handlers": None, "level": root.level}
    levels = {n: logging.getLogger(n).level for n in progress.PROJECT_LOGGERS}
    real_setup = progress.setup_logging

    def bare_setup(*a, **kw):
        if saved["handlers"] is None:
            saved["handlers"] = list(root.handlers)
            for h in saved["handlers"]:
                root.removeHandler(h)
        return real_setup(*a, **kw)
    progress.setup_logging = bare_setup
    yield
    progress.setup_logging = real_setup
    for n, lv in levels.items():
        logging.getLogger(n).setLevel(lv)
    for h in list(root.handlers):
        root.removeHandler(h)
    for h in saved["handlers"] or []:
        root.addHandler(h)
    root.setLevel(saved["level"])
    assert progress.setup_logging("%(message)s", logging.INFO) is None   # leaves pytest's; quiet off again


def test_a_configuration_made_by_someone_else_is_left_alone(restore_logging):
    root = logging.getLogger()
    theirs = logging.StreamHandler(io.StringIO())
    progress.setup_logging("%(message)s", logging.INFO, io.StringIO())    # a bare root from here on
    for h in list(root.handlers):
        root.removeHandler(h)
    root.addHandler(theirs)
    assert progress.setup_logging("%(message)s", logging.DEBUG) is None
    assert root.handlers == [theirs]
    root.removeHandler(theirs)
    first = progress.setup_logging("%(message)s", logging.INFO, io.StringIO())
    second = progress.setup_logging("%(message)s", logging.INFO, io.StringIO())
    assert root.handlers == [second] and first is not second          # a second call replaces the first


def test_bar_is_tqdm_on_a_terminal_and_lines_elsewhere():
    from tqdm import tqdm
    b = progress.bar(total=3, desc="x", stream=_Tty())
    assert isinstance(b, tqdm)
    b.close()
    assert isinstance(progress.bar(total=3, desc="x", stream=io.StringIO()), progress.LineProgress)
    assert isinstance(progress.bar(total=3, disable=True, stream=io.StringIO()), tqdm)   # disabled: silent


def test_records_and_progress_lines_interleave_as_whole_lines(restore_logging):
    out = io.StringIO()
    progress.setup_logging("%(name)s: %(message)s", logging.INFO, out)
    lg = logging.getLogger("stimuli.render")
    b = progress.bar(total=4, desc="stimuli: rendering", unit="img", stream=out)
    b.interval = 0.0                                    # a line at every step
    for i in range(4):
        b.set_postfix_str(f"group {i}")
        lg.info("group %d rendered", i)
        b.update()
    b.close()
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue()
    assert lines[:2] == ["stimuli.render: group 0 rendered",
                         "stimuli.progress: stimuli: rendering: 1/4 img (25 %), 0:00, group 0"]
    assert lines[-1] == "stimuli.progress: stimuli: rendering: 4/4 img (100 %), 0:00"
    assert len(lines) == 4 + 4 + 1


def test_inner_loops_log_at_debug_and_quiet_turns_bars_off(restore_logging):
    out = io.StringIO()
    progress.setup_logging("%(message)s", logging.INFO, out)
    for _ in progress.bar(range(3), desc="chunks", leave=False, stream=out):
        pass
    assert out.getvalue() == ""                         # DEBUG: shown with -v only
    progress.setup_logging("%(message)s", logging.DEBUG, out)
    for _ in progress.bar(range(3), desc="chunks", leave=False, stream=out):
        pass
    assert out.getvalue() == "chunks: 3/3 it (100 %), 0:00\n"
    logging.getLogger("numba.core").debug("byte code")          # -v: the project's debug log only
    logging.getLogger("numexpr.utils").info("NumExpr defaulting to 2 threads.")
    logging.getLogger("numexpr.utils").warning("a library's warning")
    assert "byte code" not in out.getvalue() and "NumExpr" not in out.getvalue()
    assert "a library's warning" in out.getvalue()
    progress.setup_logging("%(message)s", logging.WARNING, out)
    from tqdm import tqdm
    b = progress.bar(total=2, desc="x", stream=_Tty())
    assert isinstance(b, tqdm) and b.disable


def test_on_a_terminal_a_record_is_written_above_the_bar(restore_logging):
    tty = _Tty()
    progress.setup_logging("%(message)s", logging.INFO, tty)
    b = progress.bar(total=2, desc="bar", stream=tty)
    logging.getLogger("stimuli.render").info("hello")
    b.close()
    # tqdm.write lifts the bar: the record sits on a line of its own
    assert "\nhello\n" in tty.getvalue().replace("\r", "\n")


def _starts_with_cr(arg) -> bool:
    if isinstance(arg, ast.JoinedStr) and arg.values:
        arg = arg.values[0]
    return isinstance(arg, ast.Constant) and isinstance(arg.value, str) and arg.value.startswith("\r")


def test_only_the_progress_module_draws_bars():
    """Every long loop goes through stimuli.progress.bar: no other module imports tqdm
    or redraws a line with a carriage return."""
    offenders = []
    for pkg in ("stimuli", "experiment", "analysis"):
        for f in (ROOT / pkg).rglob("*.py"):
            if f == ROOT / "stimuli" / "progress.py":
                continue
            tree = ast.parse(f.read_text())
            for node in ast.walk(tree):
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom):
                    names = [node.module or ""]
                if any(n.split(".")[0] == "tqdm" for n in names):
                    offenders.append(f"{f.relative_to(ROOT)}:{node.lineno} imports tqdm")
                if isinstance(node, ast.Call) and any(map(_starts_with_cr, node.args)):
                    offenders.append(f"{f.relative_to(ROOT)}:{node.lineno} writes a carriage return")
    assert not offenders, offenders


def test_follow_moves_a_bar_to_reported_counts():
    b = progress.LineProgress(total=None, desc="pairs", interval=1e9)
    cb = progress.follow(b)
    cb(3, 10)
    cb(7, 10)
    assert (b.n, b.total) == (7, 10)
