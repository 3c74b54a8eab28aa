"""Errors a user can cause. The CLI prints their message as one line and exits with code 2."""

from __future__ import annotations


class FlightUQError(Exception):
    """Base of every user-facing error: the message names the file or option, the key, what is allowed."""


class ScenarioError(FlightUQError, ValueError):
    """A scenario file that cannot be used."""


class ConfigError(FlightUQError, ValueError):
    """A bad command-line option or run configuration."""
