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
