"""Exceptions raised for bad user input (before any solver runs)."""

from __future__ import annotations


class ScenarioError(ValueError):
    """A scenario field is missing, mistyped, out of range or infeasible.

    The message names the field and says how to fix it; the command line prints it on one
    line and exits with status 2.
    """

    def __init__(self, field: str, problem: str, fix: str = "") -> None:
        self.field = field
        self.problem = problem
        self.fix = fix
        text = f"{field}: {problem}"
        if fix:
            text += f" ({fix})"
        super().__init__(text)


class ResultsFileError(ValueError):
    """An HDF5 file is corrupt, foreign or of an unsupported layout."""


#: Longest echo of a user's value in an error message (characters).
ECHO_LIMIT = 60


def echo(value: object, limit: int = ECHO_LIMIT) -> str:
    """``repr(value)`` cut to ``limit`` characters (a hostile or huge value stays one line)."""
    try:
        text = repr(value)
    except (ValueError, RecursionError):  # e.g. an int too long to print, a deep structure
        text = f"<{type(value).__name__}>"
    text = text.replace("\n", " ")
    return text if len(text) <= limit else text[: limit - 5] + "[...]"


def distinct(a: float, b: float, digits: int = 4) -> tuple[str, str]:
    """``a`` and ``b`` printed with ``digits`` significant digits, or with as many more as
    it takes to tell them apart (so that "x is below y" is never printed as "4 W is below 4
    W")."""
    for p in range(digits, 18):
        sa, sb = f"{a:.{p}g}", f"{b:.{p}g}"
        if sa != sb or a == b:
            return sa, sb
    return repr(float(a)), repr(float(b))


class OutputWriteError(RuntimeError):
    """An output could not be written although it was checked (disk full, I/O error).

    The command line prints it on one line and exits with status 1: the input was fine, the
    temporary file is removed and any old file is left as it was.
    """
