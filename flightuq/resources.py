"""Locate bundled data (scenarios, aircraft systems) in a wheel install or a source checkout."""

from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


def bundled_dir(kind: str) -> Path:
    """Folder of bundled `kind` ("scenarios" or "aircraft").

    A wheel carries them under ``flightuq/_bundled``; an editable or source-tree run reads the
    top-level folders of the checkout.
    """
    installed = _PACKAGE / "_bundled" / kind
    if installed.is_dir():
        return installed
    return _PACKAGE.parent / kind
