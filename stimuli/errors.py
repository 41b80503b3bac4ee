"""The one base class of every mistake in a user's input that the commands report.

An exception derived from :class:`UserError` carries a message that already says
what is wrong and where (the file, row, column or key, the argument).  The
commands print it as one line and exit with status 2, never a traceback
(:func:`stimuli.cliutil.run_command`); anything else is a bug and keeps its
traceback.  The class lives apart, with no imports, so that catching it costs a
command nothing at start-up.
"""


class UserError(ValueError):
    """A user's mistake whose message names what is wrong and where."""


__all__ = ["UserError"]
