"""Error types shared by the library and the CLI.

Every error a user can cause is one of these types, so the CLI can print one clear line and exit
with the documented code instead of a traceback. The codes follow Fast Downward's driver where a
counterpart exists (see ``ExitCode``).
"""

from __future__ import annotations

import enum
from pathlib import Path


class ExitCode(enum.IntEnum):
    SOLVED = 0
    INVALID_PLAN = 1  # `symplan validate`: the plan fails or does not reach the goal
    UNSOLVABLE_RELAXED = 10  # grounding proved the goal unreachable (FD: TRANSLATE_UNSOLVABLE)
    UNSOLVABLE = 11  # search exhausted the reachable space (FD: SEARCH_UNSOLVABLE)
    EXHAUSTED = 12  # an incomplete search gave up (FD: SEARCH_UNSOLVED_INCOMPLETE)
    OUT_OF_TIME = 23  # FD: SEARCH_OUT_OF_TIME
    INTERNAL_ERROR = 30  # a bug in symplan (FD: TRANSLATE_CRITICAL_ERROR)
    # malformed or inconsistent PDDL, task, scene or data (FD: TRANSLATE_INPUT_ERROR)
    INPUT_ERROR = 31
    # valid input using a feature symplan does not support (FD: SEARCH_UNSUPPORTED)
    UNSUPPORTED = 34
    USAGE_ERROR = 36  # bad command line or missing file (FD: DRIVER_INPUT_ERROR)
    INTERRUPTED = 130  # Ctrl-C; resumable jobs can be rerun with --resume


class SymplanError(Exception):
    """Base of every error symplan raises on purpose."""

    exit_code: ExitCode = ExitCode.INPUT_ERROR


class MissingFileError(SymplanError):
    """A file named on the command line or in the API does not exist or cannot be read."""

    exit_code = ExitCode.USAGE_ERROR

    def __init__(self, path: str | Path, reason: str = "no such file") -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


class InputError(SymplanError):
    """Bad input with a location: ``file:line:column: message``."""

    exit_code = ExitCode.INPUT_ERROR

    def __init__(self, message: str, file: str | None = None, line: int | None = None,
                 column: int | None = None) -> None:
        self.message = message
        self.file = file
        self.line = line
        self.column = column
        super().__init__(self.location() + message)

    def location(self) -> str:
        parts = [str(p) for p in (self.file or "<input>", self.line, self.column) if p is not None]
        return ":".join(parts) + ": "



class UsageError(InputError):
    """A bad command-line argument or option combination (exit 36, like a missing file)."""

    exit_code = ExitCode.USAGE_ERROR


def missing_extra(command: str, extra: str, err: ModuleNotFoundError) -> UsageError:
    """The error for a command whose optional dependencies (``symplan[extra]``) are absent."""
    return UsageError(f"{command} needs the {extra} extra ({err.name} is missing): "
                      f"pip install 'symplan[{extra}]'", command)

class PDDLSyntaxError(InputError):
    """The text is not well-formed PDDL at this position; ``expected`` says what would have been."""

    def __init__(self, file: str | None, line: int | None, column: int | None, expected: str,
                 found: str | None = None) -> None:
        self.expected = expected
        self.found = found
        message = f"expected {expected}" + (f", found {found}" if found is not None else "")
        super().__init__(message, file, line, column)


class PDDLSemanticError(InputError):
    """Well-formed PDDL that does not make sense: undefined predicate, wrong arity, bad type..."""


class UnsupportedFeature(InputError):
    exit_code = ExitCode.UNSUPPORTED


class GroundingFailure(SymplanError):
    """A problem could not be grounded (for example, an action's parameters have no objects)."""

    exit_code = ExitCode.INPUT_ERROR

    def __init__(self, action: str | None, reason: str) -> None:
        self.action = action
        self.reason = reason
        super().__init__(f"cannot ground {action}: {reason}" if action else reason)


class UnsolvableTask(SymplanError):
    exit_code = ExitCode.UNSOLVABLE
