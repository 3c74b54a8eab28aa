"""`render_mode="rerun"`: every state of every episode streamed to a Rerun recording as the env steps.

Through the public recorder `flightuq.recording.FlightRecorder`, imported (with rerun, slow to import) only
when an env is made in this mode. Episode k of the env (k = 0, 1, ... per reset) is the recording's episode
k: one row per state, the start (step 0, reward 0) and the state after each decision, as `info` reports them;
the outcome when the episode ends. The recorder opens at the first step, so making and resetting an env (what
`gymnasium.utils.env_checker.check_env` does) starts no viewer and writes no file. `close()` finishes it.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from flightuq.envs.info_keys import STATE_INFO_KEYS, WEATHER_INFO_KEYS
from flightuq.errors import ConfigError
from flightuq.scenario import Scenario


class LiveRecording:
    """A `FlightRecorder` fed from the env's info: `reset(info)`, `step(info, reward)`, `close()`."""

    def __init__(
        self,
        scenario: Scenario,
        *,
        path: str | Path | None,
        connect: str | None,
        spawn: bool,
        recording_id: str | None,
        controller: str,
    ) -> None:
        from flightuq.recording import check_connect_url

        self._path = path
        with _named_as_options():
            self._options = {
                "connect": None if connect is None else check_connect_url(connect),
                "spawn": spawn,
                "recording_id": recording_id or f"flightuq-env-{uuid.uuid4().hex[:12]}",
                "scenario": scenario,
            }
        self.controller = controller
        self._recorder: Any = None
        self._episode: Any = None
        self._episodes = 0  # resets so far
        self._start: dict[str, Any] | None = None  # the reset's row, sent with the first step's

    def reset(self, info: dict[str, Any]) -> None:
        self._finish(None)
        self._episodes += 1
        self._start = self._row(info, 0.0)

    def step(self, info: dict[str, Any], reward: float) -> None:
        if self._episode is None:
            if self._start is None:  # stepped past the episode's end without a reset: nothing to add to
                return
            self._episode = self._open().episode(self._episodes - 1)
            self._episode.add_step(**self._start)
            self._start = None
        self._episode.add_step(**self._row(info, reward))
        if "outcome" in info:
            self._finish(info["outcome"])

    def render(self) -> None:
        """The stream is the output; there is no frame."""

    def close(self) -> None:
        self._finish(None)
        if self._recorder is not None:
            self._recorder.close()
            self._recorder = None

    def _open(self) -> Any:
        if self._recorder is None:
            from flightuq.recording import FlightRecorder

            with _named_as_options():  # the viewer is started or reached here
                self._recorder = FlightRecorder(self._path, **self._options)
        return self._recorder

    def _finish(self, outcome: str | None) -> None:
        if self._episode is not None:
            self._episode.finish(outcome)
            self._episode = None

    def _row(self, info: dict[str, Any], reward: float) -> dict[str, Any]:
        row: dict[str, Any] = {key: float(info[key]) for key in STATE_INFO_KEYS}
        row.update({key: info[key] for key in WEATHER_INFO_KEYS if key in info})
        row.update(
            step=int(info["decision"]),
            reward=float(reward),
            reward_terms=dict(info["reward_terms"]),
            controller=self.controller,
        )
        return row


@contextmanager
def _named_as_options() -> Iterator[None]:
    """The recorder's errors name the CLI's options; an env user set render_options."""
    try:
        yield
    except ConfigError as e:
        text = str(e).replace("--rerun-connect", "render_options['connect']")
        raise ConfigError(
            "render_mode 'rerun': " + text.replace("--rerun-spawn", "render_options['spawn']")
        ) from None
