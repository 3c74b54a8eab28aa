"""The inference kernels on the machine at hand: CPU time per row of the default agent's one forward (actor
and critics, float32, as the monitor runs it) with the square hidden layers on addmm (MKL) against oneDNN,
at the row counts the code sees (a decision, a padded batch, a batched monitor, a field chunk), in one run.
`agent.torch_networks.ONEDNN_MIN_ROWS` is the row count from which the inference takes oneDNN; where a
ratio at or above it prints below 1, oneDNN loses on this CPU.

    nice .venv/bin/python tools/bench_kernels.py [--rows 1 16 32 256 1024 4096]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import torch


def per_row_us(fn, rows: np.ndarray, repeats: int) -> float:  # type: ignore[no-untyped-def]
    """Best CPU microseconds per row of fn(rows) over `repeats` timed calls (after one untimed)."""
    fn(rows)
    calls = max(1, 2048 // len(rows))
    best = math.inf
    for _ in range(repeats):
        c0 = time.process_time()
        for _ in range(calls):
            fn(rows)
        best = min(best, (time.process_time() - c0) / calls / len(rows))
    return 1e6 * best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rows", type=int, nargs="+", default=[1, 16, 32, 256, 1024, 4096])
    parser.add_argument("--obs-dim", type=int, default=8, help="observation width (the paper task's is 8)")
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    torch.set_num_threads(1)

    from flightuq.agent.config import AgentConfig
    from flightuq.agent.inference import PolicyInference
    from flightuq.agent.sac import EnsembleSAC
    from flightuq.agent.torch_networks import ONEDNN_MIN_ROWS, onednn_linear_available

    config = AgentConfig()
    sac = EnsembleSAC(args.obs_dim, 1, config, for_training=False)
    inference = PolicyInference.of_sac(sac, float32_critics=True)
    backend = inference.backend
    print(
        f"default agent: hidden {config.hidden_sizes}, {config.ensemble_size} critics; oneDNN linear "
        f"{'available' if onednn_linear_available() else 'unavailable'}; inference takes it from "
        f"{ONEDNN_MIN_ROWS} rows\n"
    )
    print("| rows | addmm us/row | oneDNN us/row | addmm / oneDNN |")
    print("|--:|--:|--:|--:|")
    rng = np.random.default_rng(0)
    for n in args.rows:
        rows = rng.uniform(-1, 1, (n, args.obs_dim)).astype(np.float32)
        times = []
        for min_rows in (math.inf, 1):
            backend.onednn_min_rows = min_rows
            times.append(per_row_us(inference.policy_and_uncertainty, rows, args.repeats))
        print(f"| {n} | {times[0]:.2f} | {times[1]:.2f} | **{times[0] / times[1]:.2f}x** |", flush=True)


if __name__ == "__main__":
    main()
