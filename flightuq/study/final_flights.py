"""Final agents flown on both backends: the kinematic figures the paper's findings rest on, and JSBSim,
which the paper does not have, with the gap between them on the same starts.

Each run's results are cached in the report folder, keyed by the model file and the episode counts, so a
rerun of the report flies nothing again; a report built into another folder reads the study's own cache too
(`also_from`). Runs are evaluated in spawned worker processes, one torch thread each, that stop if the
driver dies.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from flightuq.fileio import atomic_write
from flightuq.run_files import MODEL_FILE
from flightuq.study.data import RunData


def final_evaluations(
    runs: list[RunData],
    jsbsim: set[str],
    cache: Path,
    *,
    episodes: int,
    jsbsim_episodes: int,
    seed: int,
    workers: int,
    say: Callable[[str], None] = print,
    also_from: Path | None = None,
) -> None:
    """Fill each run's `final` ("kinematic"; with its key in `jsbsim` also "jsbsim" and "kinematic_starts",
    the kinematic flights of the JSBSim starts) from the cache (or `also_from`, another cache folder, copied
    into it) or by flying. Runs without a model are left out (an interrupted run, or one the divergence
    guard stopped)."""
    cache.mkdir(parents=True, exist_ok=True)
    todo = []
    for run in runs:
        model = run.folder / MODEL_FILE if run.folder is not None else None
        if model is None or not model.is_file():
            continue
        stat = model.stat()
        want = {
            "model": [stat.st_size, stat.st_mtime_ns],
            "episodes": episodes,
            "jsbsim_episodes": jsbsim_episodes if run.key in jsbsim else 0,
            "seed": seed,
        }
        name = run.key.replace("/", "__") + ".json"
        path = cache / name
        cached = _read(path)
        if (cached is None or cached.get("want") != want) and also_from is not None:
            cached = _read(also_from / name)
            if cached is not None and cached.get("want") == want:
                atomic_write(path, json.dumps(cached, indent=2))
        if cached is not None and cached.get("want") == want:
            run.final = cached["results"]
        else:
            todo.append((run, path, want))
    if not todo:
        return
    say(
        f"evaluating {len(todo)} final agents ({sum(bool(w['jsbsim_episodes']) for _, _, w in todo)} on JSBSim too)"
    )
    from flightuq.study.pool_worker import stop_when_orphaned

    with ProcessPoolExecutor(
        max(1, min(workers, len(todo))), mp_context=get_context("spawn"), initializer=stop_when_orphaned
    ) as pool:
        futures = {
            pool.submit(evaluate_run, str(run.folder), want): (run, path, want) for run, path, want in todo
        }
        for future in as_completed(futures):
            run, path, want = futures[future]
            run.final = future.result()
            atomic_write(path, json.dumps({"want": want, "results": run.final}, indent=2))


def evaluate_run(folder: str, want: dict[str, Any]) -> dict[str, Any]:
    """Fly the final agent of `folder`: `episodes` kinematic, and `jsbsim_episodes` on JSBSim and kinematic
    from the same starts (episode k reset with seed + k on both)."""
    from flightuq.agent.train import configure_runtime
    from flightuq.agent.trained import load_agent
    from flightuq.episodes.evaluation import evaluate_policy
    from flightuq.registration import KINEMATIC_ID
    from flightuq.run_files import parse_run_scenario
    from flightuq.scenario import load_scenario

    configure_runtime(1)
    agent = load_agent(folder)
    scenario = (
        parse_run_scenario(agent.scenario, folder) if agent.scenario else load_scenario(agent.config.scenario)
    )
    common = {"seed": want["seed"], "uncertainty": agent.uncertainty}
    # The kinematic figures fly the kinematic env whichever backend the agent trained on.
    env_id = KINEMATIC_ID if agent.config.env_id.startswith("flightuq/") else agent.config.env_id
    out = {"kinematic": evaluate_policy(agent.act, env_id, scenario, want["episodes"], **common)}
    k = want["jsbsim_episodes"]
    if k:
        out["kinematic_starts"] = evaluate_policy(agent.act, env_id, scenario, k, **common)
        out["jsbsim"] = evaluate_policy(agent.act, env_id, scenario, k, backend="jsbsim", **common)
    return out


def _read(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None
