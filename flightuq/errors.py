"""Errors a user can cause, and outcomes a command ends with. The CLI prints the message as one line and
exits with the error's `exit_code`: 2 for bad input (printed after "error:"), others for outcomes the
message reports itself (a diverged training run: 3; an interrupted one: 130, as a shell's Ctrl-C).
"""

from __future__ import annotations


class FlightUQError(Exception):
    """Base of every user-facing error: the message names the file or option, the key, what is allowed."""

    exit_code = 2


class ScenarioError(FlightUQError, ValueError):
    """A scenario file that cannot be used."""


class ConfigError(FlightUQError, ValueError):
    """A bad command-line option or run configuration."""


def describe(e: BaseException) -> str:
    """An exception as one line: its type and message."""
    text = " ".join(str(e).split())
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


class Interrupted(FlightUQError):
    """Ctrl-C stopped a command; the message says what was kept and how to go on."""

    exit_code = 130
