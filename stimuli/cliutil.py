"""What the three command-line programs share: common arguments and one ``main`` wrapper.

``stimuli`` (:mod:`stimuli.cli`), ``experiment`` (:mod:`experiment.cli`) and
``analyze`` (:mod:`analysis.cli`) are thin: argparse, then one call into their
package's pipeline through :func:`run_command`, which turns a user's mistake
into one line on stderr and exit status 2, never a traceback::

    stimuli: error: config/my.toml: quantize.eps[1]: expected a number >= 0.0, got -3

A user error is an exception whose message already says what is wrong with
the user's input (a file, a key, an argument): a :class:`stimuli.errors.UserError`
of any layer, or a path that does not exist (:data:`USER_ERRORS`), plus what a
program adds.  Anything else is a bug and keeps its traceback.  Ctrl-C is exit
status 130 with a line saying what was kept.
"""
from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import sys
from typing import Callable, NoReturn

from stimuli.config import Config, load_config
from stimuli.errors import UserError
from stimuli.progress import setup_logging, verbosity_level

#: What every command reports as the user's mistake: a :class:`~stimuli.errors.UserError`
#: of any layer (a configuration, a BTF, a material name, a manifest, a scaling file, a
#: session file, ...) and a path that does not exist (its message names it).
USER_ERRORS: tuple[type[BaseException], ...] = (UserError, FileNotFoundError)

#: The ``[materials]`` keys that ``--size``, ``--per-ring`` and ``--seed`` override.
MATERIAL_OVERRIDES = ("size", "per_ring", "seed")


# --------------------------------------------------------------------------- arguments
def add_config(parser: argparse.ArgumentParser, default: str | None = None,
               help: str = "TOML configuration (default: config/default.toml)") -> argparse.ArgumentParser:
    """``--config FILE``: the TOML file of the command (``args.config``; ``default`` when absent)."""
    parser.add_argument("--config", default=default, metavar="FILE", help=help)
    return parser


def add_verbosity(parser: argparse.ArgumentParser, sub: bool = False) -> argparse.ArgumentParser:
    """``-v/--verbose`` (debug log, inner loops' progress too) and ``-q/--quiet`` (warnings only, no progress).

    Every command has both, on its top-level parser and on each sub-command
    (``sub=True``: there the default is ``argparse.SUPPRESS``, so ``stimuli -v make``
    and ``stimuli make -v`` mean the same).  Read back by :func:`setup_logging_from`.
    """
    default = argparse.SUPPRESS if sub else False
    group = parser.add_mutually_exclusive_group()
    group.add_argument("-v", "--verbose", action="store_true", default=default,
                       help="debug logging, with the progress of inner loops")
    group.add_argument("-q", "--quiet", action="store_true", default=default,
                       help="warnings and errors only, no progress bars")
    return parser


def setup_logging_from(args: argparse.Namespace, fmt: str) -> None:
    """Logging of a command at the level its ``-v``/``-q`` ask for, routed around its progress bars
    (:func:`stimuli.progress.setup_logging`)."""
    setup_logging(fmt, verbosity_level(getattr(args, "verbose", False), getattr(args, "quiet", False)))


def add_material_overrides(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """``--size``, ``--per-ring``, ``--seed``: the materials of the config made smaller or different.

    Read back by :func:`config_from`; None (absent) keeps the config's value.
    """
    parser.add_argument("--size", type=int, default=None, help="override materials.size (texels)")
    parser.add_argument("--per-ring", type=int, default=None, dest="per_ring",
                        help="override materials.per_ring (directions kept per ring, 0 = all 81)")
    parser.add_argument("--seed", type=int, default=None, help="override materials.seed")
    return parser


def add_common(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The arguments of every ``stimuli`` sub-command that reads materials:
    ``--config`` and the materials overrides (:func:`add_material_overrides`)."""
    add_config(parser)
    add_verbosity(parser, sub=True)
    return add_material_overrides(parser)


def add_cache_dir(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """``--cache-dir``: where content-addressed results live instead of ``[output] cache_dir``."""
    parser.add_argument("--cache-dir", default=None, help="cache folder (default: [output] cache_dir)")
    return parser


def config_from(args: argparse.Namespace) -> Config:
    """The stimuli configuration of ``args.config`` with the overrides of :func:`add_material_overrides`.

    Parameters
    ----------
    args : argparse.Namespace
        With ``config`` (a path or None: ``config/default.toml``) and, where the
        command has them, ``size``, ``per_ring`` and ``seed``.

    Raises
    ------
    ConfigError
        The file cannot be read or does not fit the schema of :mod:`stimuli.config`.
    """
    cfg = load_config(args.config)
    overrides = {k: getattr(args, k) for k in MATERIAL_OVERRIDES if getattr(args, k, None) is not None}
    if overrides:
        cfg = dataclasses.replace(cfg, materials=dataclasses.replace(cfg.materials, **overrides))
    return cfg


# --------------------------------------------------------------------------- main
def run_command(prog: str, command: Callable[[], int], user_errors: tuple[type[BaseException], ...] = (),
                interrupted: str = "interrupted") -> int:
    """Run ``command()`` as the body of program ``prog``; its exit status.

    Parameters
    ----------
    prog : str
        The program's name, the first word of every message.
    command : callable
        Does the work; returns the exit status (0 on success).
    user_errors : tuple of exception types
        The program's own user errors, besides :data:`USER_ERRORS`.
    interrupted : str
        What to say after Ctrl-C (what was kept, how to go on).

    Returns
    -------
    int
        ``command()``'s status; 2 after a user error (``prog: error: MESSAGE``
        on stderr, no traceback); 130 after Ctrl-C (``prog: INTERRUPTED``).
    """
    try:
        return command()
    except (*USER_ERRORS, *user_errors) as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: {interrupted}", file=sys.stderr)
        return 130


def exit_now(status: int) -> NoReturn:
    """End a console command with ``status`` once its work is done, without the interpreter's teardown.

    Python's exit frees every object of every module it has loaded; with numba's LLVM, SciPy,
    matplotlib and pandas loaded that alone takes about half a second of one core, after the
    last file was written.  Here the logs and the standard streams are flushed and closed, and
    the process ends at once (``os._exit``).  Only for a command's very last step, after every
    file it writes is closed and every worker joined: what a ``finally`` or ``atexit`` would still
    do is skipped.  Tests call the commands' ``main`` instead, which returns.
    """
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):     # a closed pipe or stream: nothing more can reach it
            pass
    os._exit(status)


__all__ = ["USER_ERRORS", "MATERIAL_OVERRIDES", "add_config", "add_material_overrides", "add_common",
           "add_cache_dir", "config_from", "run_command", "exit_now"]
