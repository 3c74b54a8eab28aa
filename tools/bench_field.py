"""Speed of `flightuq field` at full size, before/after ratios, and a matmul ceiling measured in the same run.

Computes the heading-averaged field of an agent (default: a fresh N = 5, 256x256 agent, whose FLOPs are a
trained one's; --run RUN for a trained run) on 200 x 200 cells x 36 headings = 1.44 M states, exactly as
`flightuq field` does, and prints:
  * before/after: the network's CPU time on each path that evaluates (u_e, u_a) at (s, pi(s)) on many states,
    in the package at --baseline (default: the last commit before the one inference object) and in the
    working tree, each in its own process, the two at the same time, the best of --repeats: the field command's and the
    trainer's snapshots (torch), `fly`'s recorded field (numpy, a 10-row slice of the grid) and the study's
    snapshots from checkpoints (`TrainedAgent.uncertainty_at`, the same slice);
  * the wall and CPU time of the whole field, split into observation building and the network part;
  * the network's FLOPs (actor + N critics, per row 2 x in x out per layer), the FLOP/s achieved, and its
    fraction of the ceiling: the same matmuls (same shapes, same dtypes, same rows per call) as plain
    `torch.mm` calls with nothing else (each layer as x @ W or W^T @ x^T, whichever is faster), timed before
    and after the field (the faster is the ceiling), and the split of that matmul time by layer group;
  * the observation time as a ratio of the field's, and of the direct `Observer.observe` on every state;
CPU times (the process's) are printed beside wall times: on a shared machine the wall time includes waiting.

    nice python tools/bench_field.py                       # full size, 1 torch thread
    nice python tools/bench_field.py --baseline none --chunk 512 1024 2048
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from baseline import BEFORE, ROOT, baseline_package, run_sides

from flightuq.agent.config import AgentConfig
from flightuq.agent.sac import EnsembleSAC
from flightuq.agent.train import configure_runtime
from flightuq.episodes.fields import GridObserver, heading_angles, policy_field, scenario_grid
from flightuq.scenario import load_scenario
from flightuq.task.observation import Observer

# Rows per forward of the detailed section (CHUNK_ROWS of the working tree's inference).
DEFAULT_CHUNK = 1024
# Paths timed on each side: (key, what it is).
PATHS = {
    "field": "field command / trainer snapshots (torch), the whole grid",
    "numpy": "fly's recorded field (numpy), 10-row slice",
    "agent": "study snapshots, TrainedAgent.uncertainty_at (torch), 10-row slice",
}


class Clock:
    """Wall and CPU seconds of a block, accumulated: the process's CPU time, all threads (numpy's BLAS may
    run several)."""

    def __init__(self) -> None:
        self.wall = self.cpu = 0.0

    def __enter__(self) -> Clock:
        self._w, self._c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc: object) -> None:
        self.wall += time.perf_counter() - self._w
        self.cpu += time.process_time() - self._c


def matmul_layers(sac: EnsembleSAC) -> list[tuple[int, int, int, torch.dtype]]:
    """(members, in, out, matmul dtype) of every layer the field evaluates: the actor's, then the critics'."""
    layers = [
        (1, lin.in_features, lin.out_features, torch.float32) for lin in [*sac.actor.hidden, sac.actor.head]
    ]
    critic = sac.critic
    last = len(critic.weights) - 1
    for k, w in enumerate(critic.weights):
        dtype = critic.hidden_matmul_dtype if 0 < k < last and critic.hidden_matmul_dtype else torch.float32
        layers.append((w.shape[0], w.shape[1], w.shape[2], dtype))
    return layers


def flops_per_row(layers: list[tuple[int, int, int, torch.dtype]]) -> int:
    return sum(2 * n * i * o for n, i, o, _ in layers)


def matmul_seconds(layers: list[tuple[int, int, int, torch.dtype]], rows: int, chunk: int) -> list[float]:
    """CPU seconds per row of each layer's matmuls alone (plain torch.mm, `chunk` rows a call, all `n`
    members), measured over `rows` rows; per layer the faster of x @ W and its transpose W^T @ x^T (MKL is
    slow on 2-column outputs, the transposed form is what the agent uses there)."""
    calls = max(1, rows // chunk)
    seconds = []
    with torch.inference_mode():
        for n, i, o, d in layers:
            best = float("inf")
            for a, b in (
                (torch.randn(chunk, i), torch.randn(i, o)),
                (torch.randn(o, i), torch.randn(i, chunk)),
            ):
                a, b = a.to(d), b.to(d)
                torch.mm(a, b)
                clock = Clock()
                with clock:
                    for _ in range(calls * n):
                        torch.mm(a, b)
                best = min(best, clock.cpu / (calls * chunk))
            seconds.append(best)
    return seconds


def layer_groups(layers: list[tuple[int, int, int, torch.dtype]]) -> dict[str, list[int]]:
    """Layer indices: the actor's, the critics' hidden-to-hidden, the critics' first and last."""
    actor = [k for k, (n, *_) in enumerate(layers) if n == 1]
    critic = [k for k in range(len(layers)) if k not in actor]
    return {"actor": actor, "critic hidden": critic[1:-1], "critic first + last": [critic[0], critic[-1]]}


def make_agent(args: argparse.Namespace) -> tuple[EnsembleSAC, str]:
    if args.run is None:
        sac = EnsembleSAC(8, 1, AgentConfig(matmul_precision=args.precision), for_training=False)
        return sac, sac.config.matmul_precision
    from flightuq.agent import load_agent

    agent = load_agent(args.run)
    return agent.agent, agent.config.agent.matmul_precision


def side_sources(sac: EnsembleSAC, side: str) -> dict[str, Any]:
    """The (obs -> (u_e, u_a)) callable of each of PATHS as the package on this side builds it."""
    from flightuq.agent.inference import policy_uncertainty_source  # both sides: the trainer's call

    tensors = {k: v.numpy() for k, v in sac.state_tensors().items()}
    obs_dim, act_dim = sac.obs_dim, sac.act_dim
    if side == "before":
        from flightuq.agent.numpy_networks import NumpyNetworks
        from flightuq.agent.uncertainty import policy_uncertainty

        numpy_path = NumpyNetworks(tensors, sac.config, obs_dim, act_dim).uncertainty_at
        return {
            "field": policy_uncertainty_source(sac)[0],
            "numpy": numpy_path,
            "agent": lambda obs: policy_uncertainty(sac.actor, sac.critic, obs),
        }
    from flightuq.agent.inference import PolicyInference

    return {
        "field": policy_uncertainty_source(sac)[0],
        "numpy": PolicyInference.from_tensors(tensors, obs_dim, act_dim, sac.config).uncertainty_at,
        "agent": PolicyInference.of_sac(sac).uncertainty_at,
    }


def measure_side(args: argparse.Namespace) -> dict[str, float]:
    """CPU seconds of each path's network calls, on this process's package (a --side run)."""
    configure_runtime(args.threads)
    sac, _ = make_agent(args)
    scenario = load_scenario("paper")
    lat, lon = scenario_grid(scenario, *args.grid)
    sources = side_sources(sac, args.side)
    network = Clock()

    def timed(obs: np.ndarray) -> Any:
        with network:
            return sources["field"](obs)

    policy_field(timed, scenario, lat, lon, args.headings)
    seconds = {"field": network.cpu}
    sample = GridObserver(scenario, lat[:10], lon, heading_angles(args.headings)).observe()
    for key in ("numpy", "agent"):
        clock = Clock()
        with clock:
            sources[key](sample)
        seconds[key] = clock.cpu
    return seconds


def compare_sides(args: argparse.Namespace) -> None:
    """Before/after CPU seconds of PATHS, each side in its own process, the two at the same time, best of
    --repeats."""
    argv = [
        str(Path(__file__).resolve()),
        *("--grid", *map(str, args.grid), "--headings", str(args.headings), "--threads", str(args.threads)),
        *("--precision", args.precision, *(["--run", str(args.run)] if args.run else [])),
    ]
    best: dict[str, dict[str, float]] = {"before": {}, "after": {}}
    with baseline_package(args.baseline) as before_root:
        for _ in range(args.repeats):
            results = run_sides({"before": before_root, "after": ROOT}, argv)
            for side, seconds in results.items():
                for key, value in seconds.items():
                    best[side][key] = min(best[side].get(key, float("inf")), value)
    print(f"\nbefore ({args.baseline}) / after (working tree), network CPU s, best of {args.repeats}:")
    print("| path | before s | after s | before / after |\n|:--|--:|--:|--:|")
    for key, name in PATHS.items():
        b, a = best["before"][key], best["after"][key]
        print(f"| {name} | {b:.2f} | {a:.2f} | {b / a:.2f}x |")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", default=None, help="a training run folder (default: a fresh N=5, 256x256 agent)")
    p.add_argument("--grid", type=int, nargs=2, default=(200, 200), metavar=("NLAT", "NLON"))
    p.add_argument("--headings", type=int, default=36)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--precision", default="auto", help="fresh agent's matmul_precision (default: auto)")
    p.add_argument("--chunk", type=int, nargs="+", default=[DEFAULT_CHUNK], help="rows per forward (details)")
    p.add_argument(
        "--baseline", default=BEFORE, help=f"git revision of the before side, or none (default {BEFORE})"
    )
    p.add_argument("--repeats", type=int, default=2, help="runs of both sides for before/after (best kept)")
    p.add_argument("--no-details", action="store_true", help="only the before/after ratios")
    p.add_argument("--side", choices=("before", "after"), help=argparse.SUPPRESS)  # one side's measurement
    args = p.parse_args()
    if args.side is not None:
        print(json.dumps(measure_side(args)))
        return
    configure_runtime(args.threads)  # as `flightuq field`: threads, and glibc keeps freed buffers
    sac, precision = make_agent(args)
    scenario = load_scenario("paper")
    lat, lon = scenario_grid(scenario, *args.grid)
    states = len(lat) * len(lon) * args.headings
    n = sac.critic.ensemble_size
    hidden = "x".join(str(lin.out_features) for lin in sac.actor.hidden)
    print(
        f"field benchmark: {len(lat)} x {len(lon)} cells x {args.headings} headings = {states:,} states; "
        f"N = {n} critics, hidden {hidden}, critic hidden matmuls {precision}, {args.threads} torch thread(s)"
    )
    print(f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    sys.stdout.flush()
    if args.baseline != "none":
        compare_sides(args)
    if not args.no_details:
        details(args, sac, scenario, lat, lon)


def details(
    args: argparse.Namespace, sac: EnsembleSAC, scenario: Any, lat: np.ndarray, lon: np.ndarray
) -> None:
    """The working tree's field against the matmul ceiling, per --chunk, and the observations' share."""
    from flightuq.agent.inference import PolicyInference

    states = len(lat) * len(lon) * args.headings
    layers = matmul_layers(sac)
    flops = flops_per_row(layers) * states
    sample_rows = min(states, 131_072)

    for chunk in args.chunk:
        before = matmul_seconds(layers, sample_rows, chunk)
        inference = PolicyInference.of_sac(sac, chunk_size=chunk)
        network, total = Clock(), Clock()

        def timed(obs: np.ndarray, inference: PolicyInference = inference, network: Clock = network):
            with network:
                return inference.uncertainty_at(obs)

        with total:
            policy_field(timed, scenario, lat, lon, args.headings)
        after = matmul_seconds(layers, sample_rows, chunk)
        per_row = [min(x, y) for x, y in zip(before, after, strict=True)]  # the faster of the two timings
        ceiling = flops_per_row(layers) / sum(per_row)
        obs_cpu, obs_wall = total.cpu - network.cpu, total.wall - network.wall
        rate = flops / network.cpu
        print(f"\nchunk {chunk} rows: full size {total.wall:.2f} s wall ({total.cpu:.2f} s CPU)")
        print(
            f"  network: {flops / 1e12:.3f} TFLOP in {network.wall:.2f} s wall ({network.cpu:.2f} s CPU) -> "
            f"{rate / 1e9:.0f} GFLOP/s (CPU time), {flops / network.wall / 1e9:.0f} GFLOP/s (wall)"
        )
        print(
            f"  matmul ceiling, same shapes and dtypes as plain torch.mm: {ceiling / 1e9:.0f} GFLOP/s -> "
            f"{rate / ceiling:.0%} of it"
        )
        groups = {
            name: (
                sum(per_row[k] for k in ks) * states,
                {str(layers[k][3]).removeprefix("torch.") for k in ks},
            )
            for name, ks in layer_groups(layers).items()
        }
        floor = sum(t for t, _ in groups.values())
        shown = ", ".join(f"{name} {t:.2f} s ({'/'.join(sorted(d))})" for name, (t, d) in groups.items())
        print(
            f"  where the network time goes: matmuls alone would take {floor:.2f} s CPU ({shown}); the other "
            f"{network.cpu - floor:.2f} s are element-wise passes (biases, ReLUs, casts), dispatch, and the matmuls "
            "running slower between those than alone"
        )
        print(
            f"  observations + heading means: {obs_wall:.2f} s wall ({obs_cpu:.2f} s CPU) = "
            f"{obs_cpu / total.cpu:.1%} of the field's CPU time"
        )

    direct_lat = lat[: max(1, len(lat) // 5)]
    la, lo, hd = np.meshgrid(direct_lat, lon, heading_angles(args.headings), indexing="ij")
    grid_s, direct_s = [], []
    for _ in range(3):  # the best of three: the machine is shared
        grid_clock, direct_clock = Clock(), Clock()
        with grid_clock:
            GridObserver(scenario, direct_lat, lon, heading_angles(args.headings)).observe()
        with direct_clock:
            Observer(scenario).observe(la.ravel(), lo.ravel(), hd.ravel())
        grid_s.append(grid_clock.cpu)
        direct_s.append(direct_clock.cpu)
    print(
        f"\nobservations on {la.size:,} states: per-cell geodesics {min(grid_s):.3f} s CPU, direct "
        f"Observer.observe on every state {min(direct_s):.3f} s CPU ({min(direct_s) / min(grid_s):.1f}x; "
        f"{min(direct_s) * states / la.size:.2f} s at full size)"
    )


if __name__ == "__main__":
    main()
