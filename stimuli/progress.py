"""Progress bars that never garble a log: a tqdm bar on a terminal, whole log lines elsewhere.

A tqdm bar redraws itself with carriage returns.  On a terminal that is what
people want; in a log file (``make stimuli 2>build.log``, a batch job, CI) every
redraw stays in the file and the next log record is glued onto the last
redraw (``…img, sphere-grassplain: leather_light]stimuli.render: …``).  So
every long loop of the project asks :func:`bar` for its bar, and every command
sets up logging with :func:`setup_logging`:

* on a terminal, :func:`bar` is a tqdm bar and log records are written through
  ``tqdm.write``, which lifts the bar, prints the line and redraws the bar below;
* anywhere else, :func:`bar` is a :class:`LineProgress`, which logs one whole
  line (``stimuli: rendering: 70/280 img (25 %), 1:02``) at most every
  ``interval`` seconds and when it ends.  A bar that is not kept after its loop
  (``leave=False``: the inner loops) logs at DEBUG level, so a log shows the
  outer progress only unless ``-v`` asks for more.
"""
from __future__ import annotations

import logging
import sys
import time
from typing import Iterable, Iterator

log = logging.getLogger("stimuli.progress")

#: Seconds between two progress lines of a :class:`LineProgress` in a log.
LOG_INTERVAL_S = 30.0

#: The project's own loggers: the level of ``-v``/``-q`` is theirs; other libraries log
#: their warnings only.
PROJECT_LOGGERS = ("stimuli", "experiment", "analysis")

#: Set by :func:`setup_logging`: a command run with ``-q`` shows no progress at all.
_state = {"quiet": False}


def is_terminal(stream=None) -> bool:
    """Whether ``stream`` (default: ``sys.stderr``) is an interactive terminal."""
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    try:
        return bool(isatty and isatty())
    except ValueError:                          # a closed stream
        return False


def _clock(seconds: float) -> str:
    m, s = divmod(int(seconds), 60)
    h, m = divmod(m, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class LineProgress:
    """The part of tqdm's interface the project uses, reported as whole log lines.

    Parameters
    ----------
    iterable : iterable, optional
        Iterated over by ``for x in bar``, counting one per item.
    total : int, optional
        Number of steps (``len(iterable)`` when it has one).
    desc, unit : str
        What is counted, as in tqdm.
    initial : int
        Steps already done.
    level : int
        Logging level of the lines.
    interval : float
        Seconds between two lines; the last line is always written.
    logger : logging.Logger, optional
        Where the lines go (default ``stimuli.progress``).
    """

    def __init__(self, iterable: Iterable | None = None, total: int | None = None, desc: str = "",
                 unit: str = "it", initial: int = 0, level: int = logging.INFO,
                 interval: float = LOG_INTERVAL_S, logger: logging.Logger | None = None):
        if total is None and iterable is not None and hasattr(iterable, "__len__"):
            total = len(iterable)
        self.iterable, self.total, self.desc, self.unit = iterable, total, desc, unit
        self.n, self.level, self.interval = int(initial), level, float(interval)
        self.log = logger or log
        self.postfix = ""
        self.start = self.last = time.monotonic()
        self.closed = False

    def line(self) -> str:
        """The current state as one line: ``desc: n/total unit (p %), m:ss[, postfix]``."""
        done = f"{self.n}/{self.total}" if self.total else f"{self.n}"
        pct = f" ({100 * self.n / self.total:.0f} %)" if self.total else ""
        tail = f", {self.postfix}" if self.postfix else ""
        return f"{self.desc}: {done} {self.unit}{pct}, {_clock(time.monotonic() - self.start)}{tail}"

    def _emit(self) -> None:
        self.last = time.monotonic()
        self.log.log(self.level, "%s", self.line())

    def update(self, n: int = 1) -> None:
        self.n += n
        if time.monotonic() - self.last >= self.interval:
            self._emit()

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        self.postfix = s

    def refresh(self) -> None:
        if time.monotonic() - self.last >= self.interval:
            self._emit()

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.postfix = ""
            self._emit()

    def __iter__(self) -> Iterator:
        for x in self.iterable:
            yield x
            self.update()
        self.close()

    def __enter__(self) -> "LineProgress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def bar(iterable: Iterable | None = None, *, total: int | None = None, desc: str = "", unit: str = "it",
        leave: bool = True, disable: bool = False, initial: int = 0, stream=None):
    """A progress bar for a long loop: tqdm on a terminal, a :class:`LineProgress` elsewhere.

    Parameters
    ----------
    iterable, total, desc, unit, initial
        As in ``tqdm.tqdm``.
    leave : bool
        Keep the bar after the loop (an outer loop).  ``False`` (an inner loop) logs
        at DEBUG level when not on a terminal.
    disable : bool
        No progress at all (the caller was asked for none, or there is nothing to do).
    stream : file, optional
        The stream a tqdm bar draws on (default ``sys.stderr``).
    """
    stream = sys.stderr if stream is None else stream
    disable = disable or _state["quiet"]
    if disable or is_terminal(stream):
        from tqdm import tqdm
        return tqdm(iterable, total=total, desc=desc, unit=unit, leave=leave, disable=disable,
                    initial=initial, dynamic_ncols=True, file=stream)
    return LineProgress(iterable, total=total, desc=desc, unit=unit, initial=initial,
                        level=logging.INFO if leave else logging.DEBUG)


def follow(bar):
    """A ``progress(done, total)`` callback that moves ``bar`` to ``done`` of ``total``
    (for code that reports its progress as counts, e.g. the difference cache)."""
    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)
    return progress


class TqdmHandler(logging.StreamHandler):
    """A stream handler that writes through ``tqdm.write``, so a record never lands on a bar's line."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            msg = self.format(record)
            if is_terminal(self.stream):
                from tqdm import tqdm
                tqdm.write(msg, file=self.stream)
            else:
                self.stream.write(msg + self.terminator)
            self.flush()
        except RecursionError:
            raise
        except Exception:
            self.handleError(record)


def verbosity_level(verbose: bool = False, quiet: bool = False) -> int:
    """The logging level of ``-v`` (DEBUG), ``-q`` (WARNING) or neither (INFO)."""
    return logging.DEBUG if verbose else logging.WARNING if quiet else logging.INFO


def setup_logging(fmt: str, level: int = logging.INFO, stream=None) -> logging.Handler | None:
    """Route every log record of the process to ``stream`` (default stderr) through tqdm.

    A level above INFO (``-q``) also turns every progress bar off.  Like
    ``logging.basicConfig``, it leaves a logging configuration that someone else
    made (a notebook's, pytest's: a root handler that is not a :class:`TqdmHandler`)
    as it is, and returns None then; a second call replaces the first one's handler.
    Returns the handler.
    """
    _state["quiet"] = level > logging.INFO
    root = logging.getLogger()
    ours = [h for h in root.handlers if isinstance(h, TqdmHandler)]
    if len(ours) != len(root.handlers):
        return None
    for h in ours:
        root.removeHandler(h)
    handler = TqdmHandler(sys.stderr if stream is None else stream)
    handler.setFormatter(logging.Formatter(fmt))
    root.addHandler(handler)
    # The project's loggers at the level asked for; every library it loads at WARNING
    # (numba's debug log alone is thousands of lines of byte code, numexpr says its
    # thread count at INFO).  A record propagates to the root's handler whatever the
    # root's own level.
    root.setLevel(max(level, logging.WARNING))
    for name in PROJECT_LOGGERS:
        logging.getLogger(name).setLevel(level)
    return handler


__all__ = ["LOG_INTERVAL_S", "PROJECT_LOGGERS", "LineProgress", "TqdmHandler", "bar", "follow", "is_terminal",
           "setup_logging", "verbosity_level"]
