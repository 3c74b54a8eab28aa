"""Live viewers: checking a viewer URL, starting a viewer (`--rerun-spawn`) and checking one listens
(`--rerun-connect`), in the caller's process, so that their errors reach the recorder's constructor."""

from __future__ import annotations

import os
import socket
import sys
from pathlib import Path
from urllib.parse import urlsplit

import rerun as rr

from flightuq.errors import ConfigError

DEFAULT_CONNECT_URL = "rerun+http://127.0.0.1:9876/proxy"
_URL_SCHEMES = ("rerun://", "rerun+http://", "rerun+https://")


def check_connect_url(url: str) -> str:
    """A viewer URL as `rr.GrpcSink` takes it; a bare host:port or port is completed. Raises ConfigError."""
    given = url = url.strip()
    if url.isdigit():
        url = f"127.0.0.1:{url}"
    if "://" not in url:
        url = f"rerun+http://{url}/proxy"
    if not url.startswith(_URL_SCHEMES) or not url.rstrip("/").endswith("/proxy") or not _host_and_port(url):
        raise ConfigError(
            f"--rerun-connect: '{given}' is not a Rerun viewer URL; allowed: rerun+http://HOST:PORT/proxy "
            f"(also rerun:// or rerun+https://), HOST:PORT or PORT (default {DEFAULT_CONNECT_URL})"
        )
    return url


def _host_and_port(url: str) -> bool:
    """The URL names a host, and a port (if any) that is a number in 1..65535."""
    address = urlsplit(url.replace("rerun://", "rerun+https://", 1))
    try:
        port = address.port  # ValueError for "xx" or a number out of range
    except ValueError:
        return False
    return bool(address.hostname) and port != 0


def live_viewers(connect: str | None, spawn: bool, spawn_port: int) -> list[str]:
    """The URLs of the live viewers to stream to: the one spawned (started here) and the one to connect to.

    Raises ConfigError, naming the option, when the viewer does not start or nothing listens at the URL."""
    urls = []
    if spawn:
        url = f"rerun+http://127.0.0.1:{spawn_port}/proxy"
        try:
            rr.spawn(
                port=spawn_port,
                connect=False,
                executable_path=_viewer_beside_python(),
                # The SDK spawns only for an enabled stream; this one starts the viewer and is dropped.
                recording=rr.RecordingStream("flightuq-viewer-launcher"),
            )
            failed = _not_listening(url)
        except Exception as e:  # the viewer binary is missing
            # The SDK's message goes on for lines with install advice: its first line says what failed.
            failed = (str(e).strip().splitlines() or [type(e).__name__])[0]
        if failed:
            raise ConfigError(
                f"--rerun-spawn: the Rerun viewer did not start on port {spawn_port} "
                f"({failed}; no display?); use --rerun-connect URL or open the .rrd later"
            )
        urls.append(url)
    if connect is not None and (url := check_connect_url(connect)) not in urls:
        if (failed := _not_listening(url)) is not None:
            raise ConfigError(
                f"--rerun-connect: no Rerun viewer at {url} ({failed}); start one with "
                "`rerun` first, or use --rerun-spawn"
            )
        urls.append(url)
    return urls


def _viewer_beside_python() -> str | None:
    """The `rerun` viewer that rerun-sdk installed next to this Python (a virtualenv's bin/, which need
    not be on PATH), or None to let the SDK search PATH."""
    viewer = Path(sys.executable).with_name("rerun.exe" if os.name == "nt" else "rerun")
    return str(viewer) if viewer.is_file() else None


def _not_listening(url: str) -> str | None:
    """Why nothing accepts connections at a viewer URL, or None when something does."""
    address = urlsplit(url.replace("rerun://", "rerun+https://", 1))
    port = address.port or (443 if address.scheme.endswith("https") else 80)
    try:
        socket.create_connection((address.hostname or "127.0.0.1", port), timeout=2.0).close()
    except OSError as e:
        return e.strerror or str(e)
    return None
