"""Findings about a plan: an error or a warning at a file, line and column."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from vehicle.errors import ExitCode, TrackpilotError

__all__ = ["Finding", "Mark", "PlanFileError", "Severity"]

Severity = Literal["error", "warning"]


@dataclass(frozen=True, slots=True)
class Mark:
    """A place in the plan file: 1-based line and column, and the data path."""

    line: int
    column: int
    path: str


@dataclass(frozen=True, slots=True)
class Finding:
    """One thing wrong with (or worth knowing about) a plan, where it is."""

    severity: Severity
    line: int
    column: int
    path: str
    message: str

    @staticmethod
    def at(mark: Mark, severity: Severity, message: str) -> Finding:
        return Finding(severity, mark.line, mark.column, mark.path, message)

    def format(self, filename: str) -> str:
        """``plans/x.yaml:14:5: error: message``, as compilers print them."""
        return f"{filename}:{self.line}:{self.column}: {self.severity}: {self.message}"

    def to_json(self) -> dict[str, object]:
        return {
            "severity": self.severity,
            "line": self.line,
            "column": self.column,
            "path": self.path,
            "message": self.message,
        }


class PlanFileError(TrackpilotError):
    """The plan file cannot be read at all (missing, a directory, not UTF-8, too big, empty)."""

    exit_code = ExitCode.USAGE
