"""The transfer experiment (docs/transfer.md): kinematic-trained agents on JSBSim, fine-tuned, and from scratch.

Per scenario (paper, paper-storm) and seed (0..N-1, `--seeds`), each evaluated on JSBSim (seeds 30000 + k,
the JSBSim vector env with 2 workers; `--episodes` at each method's final point, `--curve-episodes` at the
intermediate checkpoints of (b) and (c)):

- (a) a kinematic agent trained 40 k steps on `paper` (still air), flown on JSBSim as it is;
- (b) (a) fine-tuned on JSBSim on the scenario for 10 k steps (`--init-from`, `--learning-starts 0`, no
  `--init-buffer`: the buffer holds JSBSim transitions of the scenario only);
- (c) JSBSim from scratch on the scenario, stopped at its first checkpoint at or past (b)'s training wall time;
- (d) a kinematic agent trained 40 k steps on `paper-wind-random` (randomised wind, light turbulence);
- (e) paper-storm only: a kinematic agent trained 40 k steps on `paper-storm` itself;
- (f) paper-storm only: (a) fine-tuned on the kinematic `paper-storm` for (b)'s 10 k steps (the same
  `--init-from`, `--learning-starts 0`): the fair control for (b), fine-tuning without JSBSim;
- replicates: (a) at `--replicates` more seeds, flown on both scenarios: the untransferred agent is the
  control, and its seeds' spread is the noise floor (how far two identical configurations land apart).

Comparisons (report.md): per scenario, each pair of methods by the paired difference of JSBSim success,
episode by episode on the same starts, at each method's final point; the hierarchical bootstrap's 95 % CI
over seeds x episodes (flightuq/study/statistics.py): above 0 "higher", below "lower", straddling it
"inconclusive".

(b) and (c) are evaluated at their first checkpoint past each `--eval-every` steps and their last ((c)'s last:
its first checkpoint at or past (b)'s wall time, whatever it trained on to). Wall time is
the trainer's own (`elapsed_s` of each checkpoint or final model: training only); (b)'s curve
starts at (a)'s kinematic wall time. Runs train one after another (their wall times are the comparison).
Resumable: finished runs and evaluations are skipped, an unfinished run starts again.

    python tools/transfer_study.py --out DIR [--seeds 3] [--replicates 2] [--episodes 50] [--report-only]

writes DIR/transfer.json, DIR/transfer.png and DIR/report.md.

Wall time, measured on the 2-core AMD EPYC with the defaults (partly beside another study): training 26 runs
one at a time, ~1.5 h ((a), (d), (e) ~3.5 min each, (f) ~1 min, (b) and (c) on JSBSim at 37-46 decisions/s
~4-5 min each); evaluation 2 000 JSBSim episodes at ~5.2 s each on 2 workers, ~2.9 h: ~4.5 h in all
(docs/transfer.md). `--seeds 1 --replicates 0`: ~1.5 h by these times.
"""

from __future__ import annotations

import argparse
import io
import json
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flightuq.fileio import atomic_write

SCENARIOS = ("paper", "paper-storm")
EVAL_SEED = 30_000
FLIGHTUQ = str(Path(sys.executable).with_name("flightuq"))
METHODS = {
    "a": "(a) kinematic, flown on JSBSim",
    "b": "(b) (a) fine-tuned on JSBSim",
    "c": "(c) JSBSim from scratch",
    "d": "(d) kinematic, randomised wind",
    "e": "(e) kinematic, trained on paper-storm",
    "f": "(f) (a) fine-tuned on kinematic paper-storm",
}
COLOURS = {
    "a": "tab:blue",
    "b": "tab:orange",
    "c": "tab:green",
    "d": "tab:purple",
    "e": "tab:red",
    "f": "tab:brown",
}


@dataclass
class Settings:
    out: Path
    seeds: list[int]
    kinematic_steps: int = 40_000
    fine_steps: int = 10_000
    checkpoint_every: int = 3_334
    scratch_checkpoint_every: int = 1_667
    eval_every: int = 5_000
    episodes: int = 50
    curve_episodes: int = 20
    replicates: int = 2
    workers: int = 2
    env_workers: int = 1
    log: list[str] = field(default_factory=list)


def say(line: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {line}", flush=True)


def run_dir(s: Settings, name: str) -> Path:
    return s.out / "runs" / name


def model_meta(path: Path) -> dict[str, Any]:
    """The flightuq metadata of a model or checkpoint file (its header only)."""
    from safetensors import safe_open

    with safe_open(str(path), "pt") as f:
        return json.loads(f.metadata()["flightuq"])


def checkpoints(run: Path) -> list[tuple[int, Path]]:
    from flightuq.agent.checkpoint import checkpoint_paths

    return sorted((step, ckpt) for step, ckpt, _ in checkpoint_paths(run))


def train(s: Settings, name: str, args: list[str], *, stop_after_s: float | None = None) -> Path:
    """`flightuq train ... --out DIR/runs/NAME`, skipped if finished. With `stop_after_s`, the run is
    stopped (SIGTERM: it checkpoints and exits 143) once a checkpoint with training wall time >= stop_after_s
    is on disk. Not SIGINT: a shell starts a background job with SIGINT ignored, the trainer keeps an
    ignored signal ignored, and a study run under nohup trained (c) on to its full steps."""
    out = run_dir(s, name)
    done = out / "done.json"
    if done.is_file():
        return out
    if out.exists():
        say(f"{name}: unfinished, starting again")
        shutil.rmtree(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [FLIGHTUQ, "train", *args, "--no-progress", "--keep-checkpoints", "1000", "--out", str(out)]
    say(f"{name}: {' '.join(cmd[1:])}")
    t0 = time.perf_counter()
    with open(s.out / "runs" / f"{name}.log", "w") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        stopped_at = None
        while proc.poll() is None:
            time.sleep(2)
            if stop_after_s is None or stopped_at is not None:
                continue
            for step, ckpt in reversed(checkpoints(out)):
                try:
                    elapsed = model_meta(ckpt)["elapsed_s"]
                except Exception:  # being written
                    continue
                if elapsed >= stop_after_s:
                    stopped_at = step
                    proc.send_signal(signal.SIGTERM)
                break
        rc = proc.wait()
    if rc != 0 and not (stopped_at is not None and rc == 128 + signal.SIGTERM):
        raise SystemExit(f"{name}: flightuq train exited {rc} (see {s.out / 'runs' / (name + '.log')})")
    atomic_write(
        done,
        json.dumps(
            {"command": cmd[1:], "process_wall_s": time.perf_counter() - t0, "stopped_at": stopped_at}
        ),
    )
    say(f"{name}: done in {time.perf_counter() - t0:.0f} s")
    return out


def final_file(run: Path) -> Path:
    from flightuq.run_files import MODEL_FILE

    model = run / MODEL_FILE
    return model if model.is_file() else checkpoints(run)[-1][1]


def evaluate(s: Settings, model: Path, scenario: str, episodes: int | None = None) -> dict[str, Any]:
    """Success of the deterministic policy in `model` (a final model or checkpoint) over `episodes` (default
    s.episodes) JSBSim episodes seeded EVAL_SEED + k, flown side by side in the JSBSim vector env; cached
    beside the model."""
    episodes = s.episodes if episodes is None else episodes
    cache = model.parent / f"{model.stem}.eval-{scenario}-{episodes}.json"
    if cache.is_file():
        return json.loads(cache.read_text())
    from flightuq.agent.checkpoint import load_checkpoint
    from flightuq.agent.config import TrainConfig
    from flightuq.agent.sac import EnsembleSAC
    from flightuq.agent.spaces import to_env_action
    from flightuq.controllers.base import FunctionController
    from flightuq.episodes.batched import fly_batch
    from flightuq.episodes.summary import summarize
    from flightuq.registration import JSBSIM_ID, make_vector_env

    tensors, meta = load_checkpoint(model)
    config = TrainConfig.from_dict(meta["config"])
    config.agent.device = "cpu"
    agent = EnsembleSAC(meta["obs_dim"], meta["act_dim"], config.agent, for_training=False)
    agent.load_state_tensors(tensors, for_training=False)
    for module in (agent.actor, agent.critic, agent.target_critic):
        module.eval().requires_grad_(False)
    low = np.asarray(meta["action_low"], dtype=np.float32)
    high = np.asarray(meta["action_high"], dtype=np.float32)

    def policy(obs: np.ndarray) -> np.ndarray:
        return to_env_action(agent.act(np.asarray(obs, dtype=np.float32), deterministic=True), low, high)

    t0 = time.perf_counter()
    env = make_vector_env(JSBSIM_ID, episodes, scenario, workers=s.workers)
    try:
        flown = fly_batch(env, FunctionController(policy), seed=EVAL_SEED)
    finally:
        env.close()
    summary = summarize(flown)
    result = {
        "model": str(model.relative_to(s.out)),
        "scenario": scenario,
        "step": meta["step"],
        "train_wall_s": meta["elapsed_s"],
        "success_rate": summary["success_rate"],
        "detection_rate": summary["detection_rate"],
        "failure_rate": summary["failure_rate"],
        "outcomes": [e.outcome for e in flown],
        "mean_decisions": summary["mean_decisions"],
        "eval_wall_s": time.perf_counter() - t0,
    }
    atomic_write(cache, json.dumps(result, indent=1) + "\n")  # a half-written cache would stop a resume
    say(f"eval {result['model']} on {scenario}: {result['success_rate']:.0%} ({result['eval_wall_s']:.0f} s)")
    return result


def run_study(s: Settings) -> dict[str, Any]:
    k_steps = ["--steps", str(s.kinematic_steps)]
    jsb = ["--backend", "jsbsim", "--env-workers", str(s.env_workers)]
    runs: dict[str, Path] = {}
    until: dict[str, float] = {}  # (c) runs: their stop point, (b)'s training wall time
    for seed in s.seeds:  # kinematic trainings first: (b) and (f) need (a)
        for key, scenario in (("a", "paper"), ("d", "paper-wind-random"), ("e", "paper-storm")):
            name = f"{key}-{scenario}-s{seed}"
            runs[name] = train(s, name, ["--scenario", scenario, *k_steps, "--seed", str(seed)])
        f = f"f-paper-storm-s{seed}"
        runs[f] = train(
            s,
            f,
            [
                "--scenario", "paper-storm", "--init-from", str(runs[f"a-paper-s{seed}"]),
                "--learning-starts", "0", "--steps", str(s.fine_steps), "--seed", str(seed),
            ],
        )  # fmt: skip
    for seed in replicate_seeds(s):  # the control at more seeds: the noise floor
        name = f"a-paper-s{seed}"
        runs[name] = train(s, name, ["--scenario", "paper", *k_steps, "--seed", str(seed)])
    for seed in s.seeds:
        for scenario in SCENARIOS:
            parent = runs[f"a-paper-s{seed}"]
            b = f"b-{scenario}-s{seed}"
            runs[b] = train(
                s,
                b,
                [
                    "--scenario", scenario, *jsb, "--init-from", str(parent), "--learning-starts", "0",
                    "--steps", str(s.fine_steps), "--checkpoint-every", str(s.checkpoint_every),
                    "--seed", str(seed),
                ],
            )  # fmt: skip
            wall_b = until[f"c-{scenario}-s{seed}"] = model_meta(final_file(runs[b]))["elapsed_s"]
            c = f"c-{scenario}-s{seed}"
            runs[c] = train(
                s,
                c,
                [
                    "--scenario", scenario, *jsb, "--steps", str(4 * s.fine_steps),
                    "--checkpoint-every", str(s.scratch_checkpoint_every), "--seed", str(seed),
                ],
                stop_after_s=wall_b,
            )  # fmt: skip
    rows: list[dict[str, Any]] = []

    def add(
        method: str,
        scenario: str,
        seed: int,
        run: Path,
        model: Path,
        offset_s: float = 0.0,
        episodes: int | None = None,
    ) -> None:
        r = evaluate(s, model, scenario, episodes)
        rows.append(
            {"method": method, "seed": seed, "run": run.name, **r, "wall_s": offset_s + r["train_wall_s"]}
        )

    for seed in s.seeds:
        a = runs[f"a-paper-s{seed}"]
        wall_a = model_meta(final_file(a))["elapsed_s"]
        for scenario in SCENARIOS:
            add("a", scenario, seed, a, final_file(a))
            add(
                "d",
                scenario,
                seed,
                runs[f"d-paper-wind-random-s{seed}"],
                final_file(runs[f"d-paper-wind-random-s{seed}"]),
            )
            if scenario == "paper-storm":
                e = runs[f"e-paper-storm-s{seed}"]
                add("e", scenario, seed, e, final_file(e))
                f = runs[f"f-paper-storm-s{seed}"]
                add("f", scenario, seed, f, final_file(f), offset_s=wall_a)
            b = runs[f"b-{scenario}-s{seed}"]
            points = curve_points(b, s.eval_every)
            for ckpt in points:
                last = s.episodes if ckpt == points[-1] else s.curve_episodes
                add("b", scenario, seed, b, ckpt, offset_s=wall_a, episodes=last)
            c = runs[f"c-{scenario}-s{seed}"]
            points = curve_points(c, s.eval_every, until[c.name])
            for ckpt in points:
                add(
                    "c",
                    scenario,
                    seed,
                    c,
                    ckpt,
                    episodes=s.episodes if ckpt == points[-1] else s.curve_episodes,
                )
    for seed in replicate_seeds(s):
        a = runs[f"a-paper-s{seed}"]
        for scenario in SCENARIOS:
            add("a", scenario, seed, a, final_file(a))
    train_info = {name: run_summary(run, until.get(name)) for name, run in runs.items()}
    return {"settings": settings_dict(s), "runs": train_info, "rows": rows}


def replicate_seeds(s: Settings) -> list[int]:
    """The control's extra seeds: after the study's own."""
    first = max(s.seeds, default=-1) + 1
    return list(range(first, first + s.replicates))


def final_rows(rows: list[dict[str, Any]], scenario: str, seeds: list[int]) -> dict[str, dict[int, Any]]:
    """method -> seed -> its final point (the latest in wall time) on `scenario`, over `seeds`."""
    out: dict[str, dict[int, Any]] = {}
    for r in rows:
        if r["scenario"] != scenario or r["seed"] not in seeds:
            continue
        best = out.setdefault(r["method"], {}).get(r["seed"])
        if best is None or r["wall_s"] > best["wall_s"]:
            out[r["method"]][r["seed"]] = r
    return out


def successes(row: dict[str, Any], episodes: int) -> np.ndarray:
    return np.array([o == "success" for o in row["outcomes"][:episodes]], dtype=float)


COMPARISONS = (
    ("b", "a", "JSBSim fine-tuning against none"),
    ("b", "f", "fine-tuning on JSBSim against on the kinematic twin (the fair control)"),
    ("f", "a", "kinematic fine-tuning on the scenario against none"),
    ("e", "a", "kinematic training on the scenario against on still air"),
    ("e", "b", "kinematic training on the scenario against JSBSim fine-tuning"),
    ("d", "a", "randomised wind against still air"),
    ("c", "b", "JSBSim from scratch against fine-tuning, the same wall time"),
)


def comparisons(study: dict[str, Any]) -> list[dict[str, Any]]:
    """Each pair of `COMPARISONS` per scenario: the paired difference of success, episode by episode on the
    same starts, at the methods' final points; its CI over seeds x episodes and what it says."""
    from flightuq.study.statistics import ABOVE, BELOW, ci_verdict, paired_difference

    seeds = study["settings"]["seeds"]
    out = []
    for scenario in SCENARIOS:
        finals = final_rows(study["rows"], scenario, seeds)
        for treated, control, what in COMPARISONS:
            common = sorted(set(finals.get(treated, {})) & set(finals.get(control, {})))
            if not common:
                continue
            n = min(len(finals[m][s]["outcomes"]) for m in (treated, control) for s in common)
            diff = paired_difference(
                [successes(finals[treated][s], n) for s in common],
                [successes(finals[control][s], n) for s in common],
            )
            side = ci_verdict(diff, 0.0)
            says = "higher" if side == ABOVE else "lower" if side == BELOW else "inconclusive"
            if not diff.from_enough_seeds:
                says = "inconclusive"
            out.append(
                {
                    "scenario": scenario,
                    "treated": treated,
                    "control": control,
                    "what": what,
                    "interval": diff.to_dict(),
                    "says": says,
                    "noise": noise_floor(study["rows"], scenario),
                }
            )
    return out


def success_summaries(study: dict[str, Any]) -> list[dict[str, Any]]:
    """Per scenario and method, JSBSim success at its final point over every seed it has ((a): the study's and
    the replicates'): each seed's rate, and the mean over seeds with the hierarchical bootstrap's 95 % CI
    over seeds x episodes (an interval only from MIN_SEEDS seeds)."""
    from flightuq.study.statistics import hierarchical_bootstrap

    out = []
    for scenario in SCENARIOS:
        finals = final_rows(study["rows"], scenario, sorted({r["seed"] for r in study["rows"]}))
        for method in METHODS:
            per_seed = finals.get(method, {})
            if not per_seed:
                continue
            seeds = sorted(per_seed)
            interval = hierarchical_bootstrap(
                [successes(per_seed[s], len(per_seed[s]["outcomes"])) for s in seeds]
            )
            out.append(
                {
                    "scenario": scenario,
                    "method": method,
                    "seeds": seeds,
                    "rates": [per_seed[s]["success_rate"] for s in seeds],
                    "interval": interval.to_dict(),
                    "is_ci": interval.from_enough_seeds,
                }
            )
    return out


def noise_floor(rows: list[dict[str, Any]], scenario: str) -> dict[str, Any] | None:
    """How far apart (a)'s seeds (study seeds and replicates: one configuration) land on `scenario`."""
    finals = final_rows(rows, scenario, sorted({r["seed"] for r in rows}))
    rates = {s: r["success_rate"] for s, r in finals.get("a", {}).items()}
    if len(rates) < 2:
        return None
    return {"seeds": len(rates), "spread": max(rates.values()) - min(rates.values())}


def stop_index(found: list[tuple[int, Path]], until_s: float | None) -> int:
    """Index in `found` (checkpoints by step) of the first checkpoint with training wall time >= until_s:
    where a run stopped at until_s ends, however far it trained on; the last without one (or no until_s)."""
    if until_s is not None:
        for i, (_, ckpt) in enumerate(found):
            if model_meta(ckpt)["elapsed_s"] >= until_s:
                return i
    return len(found) - 1


def curve_points(run: Path, every: int, until_s: float | None = None) -> list[Path]:
    """A run's checkpoints to evaluate: the first one at or past each multiple of `every` steps (a vector
    env's steps come in num_envs), and its last one: with `until_s`, its stop point (`stop_index`)."""
    found = checkpoints(run)
    found = found[: stop_index(found, until_s) + 1]
    chosen: list[Path] = []
    last_bucket = 0
    for step, ckpt in found:
        if step // every > last_bucket:
            chosen.append(ckpt)
            last_bucket = step // every
    if found and found[-1][1] not in chosen:
        chosen.append(found[-1][1])
    return chosen


def run_summary(run: Path, until_s: float | None = None) -> dict[str, Any]:
    """What a run trained: to its final file, or with `until_s` to its stop point (`stop_index`);
    `trained_on_to` the steps of a run that went on to its end past that point (None for one stopped there:
    its last checkpoint, written as it stopped, is a step past the stop point)."""
    from flightuq.run_files import MODEL_FILE

    last = model_meta(final_file(run))
    found = checkpoints(run)
    meta = model_meta(found[stop_index(found, until_s)][1]) if until_s is not None and found else last
    done = json.loads((run / "done.json").read_text())
    parent = run / "parent.json"
    return {
        "command": "flightuq " + " ".join(done["command"]),
        "steps": meta["step"],
        "train_wall_s": meta["elapsed_s"],
        "decisions_per_s": meta["step"] / meta["elapsed_s"],
        "process_wall_s": done["process_wall_s"],
        "stopped_at": done["stopped_at"],
        "trained_on_to": last["step"]
        if (run / MODEL_FILE).is_file() and last["step"] > meta["step"]
        else None,
        "parent": json.loads(parent.read_text())["run"] if parent.is_file() else None,
    }


def shorten_paths(study: dict[str, Any], out: Path) -> bool:
    """Write the study folder as DIR in the runs' commands and parents (they hold this machine's absolute
    paths, and the report is published); True if any changed."""
    root = out.resolve()

    def short(word: str) -> str:
        path = Path(word)
        if path.is_absolute() and path.resolve().is_relative_to(root):
            return str(Path("DIR") / path.resolve().relative_to(root))
        return word

    changed = False
    for info in study["runs"].values():
        was = (info["command"], info.get("parent"))
        info["command"] = " ".join(short(word) for word in info["command"].split(" "))
        if info.get("parent"):
            info["parent"] = short(info["parent"])
        changed |= (info["command"], info.get("parent")) != was
    return changed


def settings_dict(s: Settings) -> dict[str, Any]:
    return {
        "seeds": s.seeds,
        "kinematic_steps": s.kinematic_steps,
        "fine_steps": s.fine_steps,
        "checkpoint_every": s.checkpoint_every,
        "scratch_checkpoint_every": s.scratch_checkpoint_every,
        "eval_every": s.eval_every,
        "episodes": s.episodes,
        "curve_episodes": s.curve_episodes,
        "replicates": replicate_seeds(s),
        "eval_seeds": f"{EVAL_SEED} + k, k < {s.episodes}",
        "eval_workers": s.workers,
        "env_workers": s.env_workers,
    }


def curves(rows: list[dict[str, Any]], method: str, scenario: str) -> dict[int, list[tuple[float, float]]]:
    """Per seed, (wall s, success) points of a method on a scenario, in wall order; (b) starts at (a)."""
    out: dict[int, list[tuple[float, float]]] = {}
    for r in rows:
        if r["method"] == method and r["scenario"] == scenario:
            out.setdefault(r["seed"], []).append((r["wall_s"], r["success_rate"]))
    if method == "b":
        for r in rows:
            if r["method"] == "a" and r["scenario"] == scenario and r["seed"] in out:
                out[r["seed"]].append((r["wall_s"], r["success_rate"]))
    return {seed: sorted(points) for seed, points in out.items()}


def figure(study: dict[str, Any], path: Path) -> None:
    """Top: each method's JSBSim success against training wall time ((b), (c): a line per seed, the band
    between seeds at their shared checkpoints). Bottom: success at each final point, a dot per seed, and the
    mean over seeds with its 95 % CI (from MIN_SEEDS seeds)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = study["rows"]
    n = study["settings"]["episodes"]
    curve_n = study["settings"].get("curve_episodes", n)
    fig = Figure(figsize=(11, 8.4), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, len(SCENARIOS), sharey=True)
    for ax, scenario in zip(axes[0], SCENARIOS, strict=True):
        for method, label in METHODS.items():
            per_seed = curves(rows, method, scenario)
            if not per_seed:
                continue
            colour = COLOURS[method]
            if method in ("b", "c"):
                for i, points in enumerate(per_seed.values()):
                    x, y = np.array(points).T
                    ax.plot(x / 60, 100 * y, "-o", color=colour, lw=1 if len(per_seed) > 1 else 1.8, ms=3.5,
                            alpha=0.6 if len(per_seed) > 1 else 1.0, label=label if i == 0 else None)  # fmt: skip
                if len(per_seed) > 1:  # mean and spread over seeds at their shared checkpoints
                    m = min(len(p) for p in per_seed.values())
                    xs = np.array([[p[j][0] for j in range(m)] for p in per_seed.values()]).mean(0)
                    ys = 100 * np.array([[p[j][1] for j in range(m)] for p in per_seed.values()])
                    ax.fill_between(xs / 60, ys.min(0), ys.max(0), color=colour, alpha=0.15, lw=0)
            else:
                pts = np.array([p for points in per_seed.values() for p in points])
                ax.scatter(pts[:, 0] / 60, 100 * pts[:, 1], color=colour, marker="s", s=45, zorder=3,
                           label=label, edgecolor="k", lw=0.5, alpha=0.8)  # fmt: skip
        ax.set_title(
            f"{scenario}: success against training wall time\n(b), (c): a line per seed, shaded: their range",
            fontsize=9,
        )
        ax.set_xlabel("training wall time [min] (kinematic + JSBSim)")
        ax.set_ylim(-5, 105)
        ax.grid(alpha=0.3)
        ax.set_ylabel("success rate on JSBSim [%]")
    summaries = success_summaries(study)
    for ax, scenario in zip(axes[1], SCENARIOS, strict=True):
        shown = [x for x in summaries if x["scenario"] == scenario]
        for i, x in enumerate(shown):
            rates = 100 * np.array(x["rates"])
            jitter = np.linspace(-0.18, 0.18, len(rates)) if len(rates) > 1 else np.zeros(1)
            ax.scatter(i + jitter, rates, color=COLOURS[x["method"]], s=28, edgecolor="k", lw=0.4, zorder=3)
            ci = x["interval"]
            if x["is_ci"]:
                ax.errorbar(i + 0.32, 100 * ci["estimate"], fmt="D", color="k", ms=5, capsize=4,
                            yerr=[[100 * (ci["estimate"] - ci["low"])], [100 * (ci["high"] - ci["estimate"])]])  # fmt: skip
            else:
                ax.plot(i + 0.32, 100 * ci["estimate"], "D", color="0.5", ms=5)
        ax.set_xticks(
            range(len(shown)),
            [f"({x['method']})\n{len(x['seeds'])} × {n}" for x in shown],
            fontsize=8,
        )
        ax.set_xlim(-0.6, len(shown) - 0.3)
        ax.set_title(f"{scenario}: final points (dots: seeds; ◆: mean, 95 % CI)", fontsize=9)
        ax.set_xlabel("method, n = seeds × episodes")
        ax.set_ylim(-5, 105)
        ax.grid(alpha=0.3, axis="y")
        ax.set_ylabel("success rate on JSBSim [%]")
    handles, labels = axes[0][-1].get_legend_handles_labels()  # the storm panel has every method
    fig.legend(
        handles, labels, loc="outside lower center", ncols=min(3, len(labels)), fontsize=8, frameon=False
    )
    seeds = study["settings"]["seeds"]
    replicates = study["settings"].get("replicates", [])
    fig.suptitle(
        f"Transfer kinematic → JSBSim (c172p), flown on JSBSim; n = {len(seeds)} "
        f"seed{'s' if len(seeds) > 1 else ''} {seeds}"
        + (f" ((a) also at {replicates})" if replicates else "")
        + f"; {n} episodes per final point"
        + (f", {curve_n} at the curves' others" if curve_n != n else ""),
        fontsize=10,
    )
    png = io.BytesIO()
    fig.savefig(png, format="png", dpi=110)
    atomic_write(path, png.getvalue())


def report(study: dict[str, Any]) -> str:
    rows, runs, st = study["rows"], study["runs"], study["settings"]
    n = st["episodes"]
    lines = [
        "# Transfer study: report",
        "",
        f"Seeds {st['seeds']}; success over {n} JSBSim episodes (reset seeds {st['eval_seeds']}, the same for "
        "every model); wall time is training wall time (the trainer's `elapsed_s`), kinematic included for "
        "(b). (b): its last checkpoint; (c): its first checkpoint at or past (b)'s wall time; the curves are in "
        "transfer.json and transfer.png.",
        "",
        "| scenario | method | seed | success | detected | timed out | failure | steps (kinematic + JSBSim) "
        "| wall s | decisions/s (fine-tune's) |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for scenario in SCENARIOS:
        for method, label in METHODS.items():
            picked = [r for r in rows if r["method"] == method and r["scenario"] == scenario]
            for seed in sorted({r["seed"] for r in picked}):
                r = max((r for r in picked if r["seed"] == seed), key=lambda r: r["wall_s"])
                info = runs[r["run"]]
                steps = f"{info['steps']:,}"
                rate = f"{info['decisions_per_s']:.0f}"
                if method in ("b", "f"):
                    parent = runs[f"a-paper-s{seed}"]
                    steps = f"{parent['steps']:,} + {info['steps']:,}"
                    rate = f"{parent['decisions_per_s']:.0f} ({info['decisions_per_s']:.0f})"
                lines.append(
                    f"| {scenario} | {label} | {seed} | {r['success_rate']:.0%} | {r['detection_rate']:.0%} "
                    f"| {r['outcomes'].count('truncated') / len(r['outcomes']):.0%} | {r['failure_rate']:.0%} "
                    f"| {steps} | {r['wall_s']:.0f} | {rate} |"
                )
    lines += [
        "",
        "Success at each method's final point over its seeds ((a): the study's and the replicates'): the mean "
        "over seeds with the hierarchical bootstrap's 95 % CI over seeds x episodes (none under three seeds).",
        "",
        "| scenario | method | n (seeds × episodes) | success, mean [95 % CI] | per seed |",
        "|---|---|---:|---:|---|",
    ]
    for x in success_summaries(study):
        i = x["interval"]
        ci = f" [{100 * i['low']:.0f}, {100 * i['high']:.0f}]" if x["is_ci"] else ""
        per_seed = ", ".join(f"{s}: {100 * r:.0f}" for s, r in zip(x["seeds"], x["rates"], strict=True))
        lines.append(
            f"| {x['scenario']} | {METHODS[x['method']]} | {i['agents']} × {i['n'] // max(1, i['agents'])} "
            f"| {100 * i['estimate']:.0f} %{ci} | {per_seed} |"
        )
    lines += [
        "",
        "Comparisons at each method's final point: the paired difference of JSBSim success (episode by episode, "
        "the same starts), mean over seeds of each seed's mean, with the hierarchical bootstrap's 95 % CI over "
        "seeds x episodes; *higher* / *lower* when the CI lies wholly above / below 0, else *inconclusive* "
        "(also under three seeds). Noise floor: (a)'s seeds (the study's and the replicates', one "
        "configuration) differ by up to the spread shown.",
        "",
        "| scenario | comparison | difference [95 % CI] | n | says | noise floor ((a) seeds) |",
        "|---|---|---:|---:|---|---:|",
    ]
    for c in comparisons(study):
        i, noise = c["interval"], c["noise"]
        floor = f"{100 * noise['spread']:.0f} points ({noise['seeds']} seeds)" if noise else "-"
        lines.append(
            f"| {c['scenario']} | ({c['treated']}) − ({c['control']}): {c['what']} | "
            f"{100 * i['estimate']:+.0f} [{100 * i['low']:+.0f}, {100 * i['high']:+.0f}] points | "
            f"{i['agents']} × {i['n'] // max(1, i['agents'])} | {c['says']} | {floor} |"
        )
    lines += ["", "Every evaluated point (method, seed, training step, wall s, success):", ""]
    lines += [
        "| scenario | method | seed | step | wall s | success | outcomes |",
        "|---|---|---:|---:|---:|---:|---|",
    ]
    for scenario in SCENARIOS:
        for r in sorted(
            (r for r in rows if r["scenario"] == scenario),
            key=lambda r: (r["method"], r["seed"], r["wall_s"]),
        ):
            counts = {o: r["outcomes"].count(o) for o in sorted(set(r["outcomes"]))}
            lines.append(
                f"| {scenario} | {r['method']} | {r['seed']} | {r['step']:,} | {r['wall_s']:.0f} "
                f"| {r['success_rate']:.0%} | {', '.join(f'{k} {v}' for k, v in counts.items())} |"
            )
    lines += ["", "Runs:", ""]
    for name, info in runs.items():
        stop = f", stopped at its checkpoint of step {info['stopped_at']:,}" if info["stopped_at"] else ""
        if info.get("trained_on_to"):
            stop = (
                f", read to its stop point (step {info['steps']:,}): it ignored the stop and trained on to step "
                f"{info['trained_on_to']:,}, not evaluated"
            )
        lines.append(
            f"- `{name}`: {info['steps']:,} steps in {info['train_wall_s']:.0f} s ({info['decisions_per_s']:.0f} "
            f"decisions/s{stop}): `{info['command']}`"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--out", type=Path, required=True, help="study folder (runs/, transfer.json/png, report.md)"
    )
    ap.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1 (default 3)")
    ap.add_argument(
        "--replicates",
        type=int,
        default=2,
        help="more seeds of (a), the control, for the noise floor (default 2)",
    )
    ap.add_argument("--report-only", action="store_true", help="redraw from OUT/transfer.json, run nothing")
    ap.add_argument("--kinematic-steps", type=int, default=40_000)
    ap.add_argument("--fine-steps", type=int, default=10_000)
    ap.add_argument("--checkpoint-every", type=int, default=3_334, help="(b)'s checkpoints; (c)'s: half")
    ap.add_argument("--eval-every", type=int, default=5_000, help="steps between evaluated checkpoints")
    ap.add_argument(
        "--episodes", type=int, default=50, help="JSBSim episodes at each final point (default 50)"
    )
    ap.add_argument(
        "--curve-episodes", type=int, default=20, help="JSBSim episodes at (b)'s and (c)'s other checkpoints"
    )
    args = ap.parse_args()
    s = Settings(
        out=args.out,
        seeds=list(range(args.seeds)),
        kinematic_steps=args.kinematic_steps,
        fine_steps=args.fine_steps,
        checkpoint_every=args.checkpoint_every,
        eval_every=args.eval_every,
        scratch_checkpoint_every=max(args.checkpoint_every // 2, 8),
        episodes=args.episodes,
        curve_episodes=args.curve_episodes,
        replicates=args.replicates,
    )
    for name in ("seeds", "episodes", "curve_episodes"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')}: must be >= 1 (got {getattr(args, name)})")
    if args.replicates < 0:
        ap.error(f"--replicates: must be >= 0 (got {args.replicates})")
    s.out.mkdir(parents=True, exist_ok=True)
    path = s.out / "transfer.json"
    if args.report_only:
        study = json.loads(path.read_text())
        changed = shorten_paths(study, s.out)  # one written before paths were shortened
    else:
        t0 = time.perf_counter()
        study = run_study(s)
        study["study_wall_s"] = time.perf_counter() - t0
        shorten_paths(study, s.out)
        changed = True
    if changed:
        atomic_write(path, json.dumps(study, indent=1) + "\n")
    figure(study, s.out / "transfer.png")
    atomic_write(s.out / "report.md", report(study))
    say(f"wrote {path}, {s.out / 'transfer.png'}, {s.out / 'report.md'}")


if __name__ == "__main__":
    main()
