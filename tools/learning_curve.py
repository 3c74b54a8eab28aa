"""Learning-floor experiment: does flightuq's agent learn the paper task, fast, and stay learned?

For each lambda_e and seed, trains on the kinematic backend with an evaluation of `--eval-episodes`
deterministic episodes (random start headings, the same starts at every evaluation) every `--eval-every`
environment steps, then checks the floor:

    reaches >= 95 % success within --reach-by steps (default 50 k) and stays >= 90 % at every later
    evaluation up to --steps (default 200 k).

With --sb3 it trains Stable-Baselines3 SAC (its defaults: 2 critics, 256x256, batch 256, one gradient step
per env step) on the same env with the same evaluation, and compares the training wall time to 95 %
(evaluation time excluded on both sides). Prints a table and writes <out>/summary.json.

    nice python tools/learning_curve.py --steps 200000 --seeds 0 1 2 --lambda-e 0 1e-3 [--sb3]
    nice python tools/learning_curve.py --steps 50000 --seeds 0 --lambda-e 0      # a short first look

Any further `flightuq train` option can follow `--` (e.g. `-- --cvar-alpha 0.5`). Runs already finished
in --out are summarised, not retrained (so separate invocations can share one --out); `--jobs 2` trains two
runs at once.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

REACH, STAY = 0.95, 0.90


def floor_verdict(evals: list[dict], reach_by: int) -> dict:
    """First step at >= 95 %, whether that is within reach_by, and the worst success rate after it."""
    reached = next((e for e in evals if e["success_rate"] >= REACH), None)
    later = [e["success_rate"] for e in evals if reached is not None and e["step"] > reached["step"]]
    return {
        "reach_step": None if reached is None else reached["step"],
        "reach_wall_s": None if reached is None else reached["train_wall_s"],
        "worst_after_reach": min(later) if later else None,
        "final_success": evals[-1]["success_rate"] if evals else None,
        "passed": reached is not None and reached["step"] <= reach_by and all(s >= STAY for s in later),
    }


def run_flightuq(args: argparse.Namespace, lambda_e: float, seed: int, extra: list[str]) -> dict:
    from flightuq.cli import main

    out = args.out / f"flightuq-le{lambda_e:g}-seed{seed}"
    argv = [
        "train",
        "--scenario",
        args.scenario,
        "--steps",
        str(args.steps),
        "--seed",
        str(seed),
        "--lambda-e",
        str(lambda_e),
        "--eval-every",
        str(args.eval_every),
        "--eval-episodes",
        str(args.eval_episodes),
        "--out",
        str(out),
        "--no-progress",
        *extra,
    ]
    if (out / "config.json").exists():
        argv = ["train", "--resume", str(out), "--no-progress"]
    if not (out / "model.safetensors").exists():
        rc = main(argv)
        if rc != 0:
            return {"run": str(out), "error": f"flightuq train exited {rc}", "passed": False}
    evals = [json.loads(line) for line in (out / "evals.jsonl").read_text().splitlines() if line.strip()]
    metrics = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines() if line.strip()]
    return {
        "run": str(out),
        "evals": [(e["step"], e["success_rate"]) for e in evals],
        "train_wall_s": metrics[-1]["wall_s"],
        **floor_verdict(evals, args.reach_by),
    }


def run_sb3(args: argparse.Namespace, seed: int) -> dict:
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import Logger

    import flightuq  # noqa: F401
    from flightuq.episodes.evaluation import evaluate_policy

    torch.set_num_threads(1)
    evals: list[dict] = []

    class Evaluate(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.t_start = time.perf_counter()
            self.eval_s = 0.0

        def _on_step(self) -> bool:
            if self.num_timesteps % args.eval_every == 0:
                t = time.perf_counter()
                r = evaluate_policy(
                    lambda obs: self.model.predict(obs, deterministic=True)[0],
                    "flightuq/HeadingKinematic-v0",
                    args.scenario,
                    args.eval_episodes,
                    seed=10_000 + seed,
                )
                evals.append(
                    {"step": self.num_timesteps, "train_wall_s": t - self.t_start - self.eval_s, **r}
                )
                self.eval_s += time.perf_counter() - t
                print(
                    f"sb3 seed {seed} step {self.num_timesteps}: success {r['success_rate']:.2f}", flush=True
                )
            return True

    out = args.out / f"sb3-seed{seed}"
    if (out / "result.json").exists():  # done in an earlier invocation: summarise it again
        return json.loads((out / "result.json").read_text())
    env = gym.make("flightuq/HeadingKinematic-v0", scenario=args.scenario)
    model = SAC("MlpPolicy", env, seed=seed, device="cpu", verbose=0)
    model.set_logger(Logger(None, []))  # SB3's default logger makes a folder in /tmp per learn()
    callback = Evaluate()
    model.learn(total_timesteps=args.sb3_steps or args.steps, callback=callback)
    wall = time.perf_counter() - callback.t_start - callback.eval_s
    result = {
        "run": str(out),
        "evals": [(e["step"], e["success_rate"]) for e in evals],
        "train_wall_s": wall,
        **floor_verdict(evals, args.reach_by),
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "evals.jsonl").write_text("".join(json.dumps(e) + "\n" for e in evals))
    (out / "result.json").write_text(json.dumps(result, indent=2))
    return result


def run_one(args: argparse.Namespace, job: tuple, extra: list[str]) -> dict:
    """One run of the experiment: ("flightuq", lambda_e, seed) or ("sb3-sac", None, seed)."""
    agent, lam, seed = job
    if agent == "sb3-sac":
        return {"agent": agent, "lambda_e": None, "seed": seed, **run_sb3(args, seed)}
    return {"agent": agent, "lambda_e": lam, "seed": seed, **run_flightuq(args, lam, seed, extra)}


def _exit_with_parent(parent_pid: int) -> None:
    """Worker initializer: end this worker when the parent is gone (a killed parent otherwise leaves its
    --jobs workers training on; the runs resume from their last checkpoint)."""

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def main() -> int:
    argv = sys.argv[1:]
    extra = argv[argv.index("--") + 1 :] if "--" in argv else []
    argv = argv[: argv.index("--")] if "--" in argv else argv
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="paper")
    p.add_argument("--steps", type=int, default=200_000)
    p.add_argument("--reach-by", type=int, default=50_000)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--lambda-e", type=float, nargs="+", default=[0.0, 1e-3])
    p.add_argument("--eval-every", type=int, default=10_000)
    p.add_argument("--eval-episodes", type=int, default=100)
    p.add_argument("--sb3", action="store_true", help="also train SB3 SAC with the same budget")
    p.add_argument("--sb3-steps", type=int, default=None, help="SB3's budget if not --steps")
    p.add_argument("--sb3-seeds", type=int, nargs="+", default=None, help="SB3's seeds if not --seeds")
    p.add_argument("--sb3-only", action="store_true", help="train only SB3 SAC (implies --sb3)")
    p.add_argument(
        "--jobs",
        type=int,
        default=1,
        help="runs trained at once, one process each (default 1; wall times then share the machine)",
    )
    p.add_argument("--out", type=Path, default=Path("runs/learning-curve"))
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    # Finished runs in --out are summarised again rather than retrained; unfinished ones resume.
    jobs = [] if args.sb3_only else [("flightuq", lam, seed) for lam in args.lambda_e for seed in args.seeds]
    if args.sb3 or args.sb3_only:
        jobs += [("sb3-sac", None, seed) for seed in args.sb3_seeds or args.seeds]
    if args.jobs > 1:
        with ProcessPoolExecutor(
            args.jobs,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_exit_with_parent,
            initargs=(os.getpid(),),
        ) as pool:
            results = list(pool.map(run_one, [args] * len(jobs), jobs, [extra] * len(jobs)))
    else:
        results = [run_one(args, job, extra) for job in jobs]
    for r in results:
        print(json.dumps({k: v for k, v in r.items() if k != "evals"}), flush=True)

    print(
        f"\nfloor: >= {REACH:.0%} by {args.reach_by} steps, then >= {STAY:.0%} at every evaluation to {args.steps}"
    )
    print(
        f"{'agent':10} {'lambda_e':>8} {'seed':>4} {'95% at':>8} {'wall to 95%':>12} {'worst after':>11} "
        f"{'final':>6} {'train wall':>10}  floor"
    )
    for r in results:

        def fmt(v, f):
            return "-" if v is None else format(v, f)

        print(
            f"{r['agent']:10} {fmt(r['lambda_e'], 'g'):>8} {r['seed']:>4} {fmt(r.get('reach_step'), 'd'):>8} "
            f"{fmt(r.get('reach_wall_s'), '.0f'):>11}s {fmt(r.get('worst_after_reach'), '.2f'):>11} "
            f"{fmt(r.get('final_success'), '.2f'):>6} {fmt(r.get('train_wall_s'), '.0f'):>9}s  "
            f"{'PASS' if r['passed'] else 'FAIL'}"
        )
    sb3 = [
        r["reach_wall_s"] for r in results if r["agent"] == "sb3-sac" and r.get("reach_wall_s") is not None
    ]
    ours = [
        r["reach_wall_s"] for r in results if r["agent"] == "flightuq" and r.get("reach_wall_s") is not None
    ]
    if sb3 and ours:
        ratio = (sum(ours) / len(ours)) / (sum(sb3) / len(sb3))
        print(f"mean wall time to 95 %: flightuq / SB3 = {ratio:.2f} (goal <= 0.5)")
    (args.out / "summary.json").write_text(json.dumps(results, indent=2))
    return 0 if all(r["passed"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
