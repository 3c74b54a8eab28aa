"""Throughput of the agent's gradient step against SB3 SAC and against a matmul FLOP ceiling, one run.

Prints gradient steps/s of:
  * flightuq's EnsembleSAC (N Gaussian critics, batched) on a replay buffer of kinematic-env transitions;
  * Stable-Baselines3 SAC (2 critics, the same widths and batch) on the same env (`model.train`);
and the matmul FLOPs one flightuq step performs, as GFLOP/s against the best fp32 matmul rate of this CPU
measured in the same run (one bmm of the ensemble's own hidden-layer shape). With --loop it also times the
critic ensemble's forward + backward as one batched computation vs a Python loop over N nn.Sequential.

    nice python tools/bench_agent.py                # N = 5, 256x256, batch 256, 1 thread, fp32 and bf16
    nice python tools/bench_agent.py --loop --steps 100
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch


def fill_buffer(n: int, seed: int = 0):
    """n transitions of random flight in the kinematic env, as the agent's ReplayBuffer."""
    from flightuq.agent.buffer import ReplayBuffer
    from flightuq.agent.spaces import make_vector_env

    env = make_vector_env("flightuq/HeadingKinematic-v0", 16, "paper")
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(n, obs.shape[1], 1)
    autoreset = np.zeros(16, dtype=bool)
    while len(buf) < n:
        act = rng.uniform(-1, 1, (16, 1)).astype(np.float32)
        nxt, rew, term, trunc, _ = env.step(act)
        real = ~autoreset  # next-step autoreset: skip the reset steps
        buf.add(obs[real], act[real], rew[real], nxt[real], term[real])
        autoreset = term | trunc
        obs = nxt
    return buf


def flightuq_step(args, buf, matmul_precision: str = "float32"):
    from flightuq.agent.config import AgentConfig
    from flightuq.agent.sac import Batch, EnsembleSAC

    cfg = AgentConfig(
        ensemble_size=args.ensemble,
        hidden_sizes=(args.hidden, args.hidden),
        batch_size=args.batch,
        matmul_precision=matmul_precision,
    )
    agent = EnsembleSAC(buf.obs_dim, buf.act_dim, cfg.validate())
    rng = np.random.default_rng(0)

    def step():
        agent.update(Batch.from_numpy(buf.sample(args.batch, rng), agent.device), 1e-3, 0.0)

    return step


def sb3_step(args):
    import gymnasium as gym
    from stable_baselines3 import SAC
    from stable_baselines3.common.logger import Logger

    import flightuq  # noqa: F401

    env = gym.make("flightuq/HeadingKinematic-v0", scenario="paper")
    model = SAC(
        "MlpPolicy",
        env,
        batch_size=args.batch,
        learning_starts=2000,
        device="cpu",
        seed=0,
        policy_kwargs={"net_arch": [args.hidden, args.hidden]},
    )
    model.set_logger(Logger(None, []))  # SB3's default logger makes a folder in /tmp per learn()
    model.learn(total_timesteps=2000)  # fills the buffer; no gradient step before learning_starts
    return lambda: model.train(gradient_steps=1, batch_size=args.batch)


def rate(fn, steps: int) -> float:
    """Calls per second over `steps` calls."""
    t = time.perf_counter()
    for _ in range(steps):
        fn()
    return steps / (time.perf_counter() - t)


def interleaved_best(fns: dict, steps: dict, repeats: int) -> dict:
    """Best rate of each function over `repeats` rounds, the functions alternating within each round: the
    2 cores are shared, so the least disturbed window of each is the fairest comparison."""
    for name, fn in fns.items():  # warm-up
        rate(fn, max(5, steps[name] // 10))
    best = dict.fromkeys(fns, 0.0)
    for _ in range(repeats):
        for name, fn in fns.items():
            best[name] = max(best[name], rate(fn, steps[name]))
    return best


def matmul_kernel(args, dtype=torch.float32):
    """One bmm of the hidden layer's shape over the fused batch, (N, 2B, h) x (N, h, h), and its FLOPs."""
    x = torch.randn(args.ensemble, 2 * args.batch, args.hidden, dtype=dtype)
    w = torch.randn(args.ensemble, args.hidden, args.hidden, dtype=dtype)
    return (lambda: torch.bmm(x, w)), 2 * args.ensemble * 2 * args.batch * args.hidden * args.hidden


def flops_per_step(args, obs_dim: int, act_dim: int = 1) -> tuple[float, float]:
    """Matmul FLOPs of one EnsembleSAC.update (see sac.py's steps), counted from the layer shapes, as
    (critics' hidden-to-hidden layers, everything else): --matmul-precision bfloat16 runs the first part
    in bfloat16. The target evaluates 2 members under the pair_min rule, all N otherwise."""
    from flightuq.agent.config import AgentConfig

    target_members = 2 if AgentConfig().target_rule == "pair_min" else args.ensemble
    h, b, n = args.hidden, args.batch, args.ensemble
    critic = [(obs_dim + act_dim) * h, h * h, h * 2]  # in*out per layer
    actor = [obs_dim * h, h * h, h * 2 * act_dim]
    # Per critic layer, in units of in*out: forward on [(s, a); (s, a~)] (2B rows), input gradients of the
    # upper layers on all rows, weight gradients on the (s, a) rows, the target pair's forward on s'.
    per_layer = 2 * n * (2 * b) + 2 * n * b + 2 * target_members * b
    hidden = (per_layer + 2 * n * (2 * b)) * sum(critic[1:-1])
    other = per_layer * (critic[0] + critic[-1]) + 2 * n * (2 * b) * critic[-1]
    other += 2 * n * b * act_dim * h  # first layer: the actor rows' action columns only
    other += 2 * b * sum(actor) * 2 + 2 * b * sum(actor) + 2 * b * sum(actor[1:])  # 2 fwd, dW, dx
    return float(hidden), float(other)


def sb3_flops_per_step(args, obs_dim: int, act_dim: int = 1) -> float:
    """The same count for SB3 SAC's step: 2 critics; its actor loss backpropagates through both critics
    including their weight gradients (they are discarded), and the target uses both target critics."""
    h, b = args.hidden, args.batch
    critic = 2 * b * sum([(obs_dim + act_dim) * h, h * h, h * 2])  # one critic, forward, B rows
    actor = 2 * b * sum([obs_dim * h, h * h, h * 2 * act_dim])
    critic_step = 2 * critic * 3  # forward + weight and input gradients, 2 critics
    target = 2 * critic
    actor_step = 2 * critic * 3 + 3 * actor + actor  # through both critics; actor fwd on s and s', bwd on s
    return float(critic_step + target + actor_step)


def bench_loop(args) -> None:
    """Critic ensemble forward + backward on 2B rows: batched tensors vs a Python loop of N modules."""
    from torch import nn

    from flightuq.agent.networks import GaussianCriticEnsemble

    h, n, rows, d = args.hidden, args.ensemble, 2 * args.batch, 9
    batched = GaussianCriticEnsemble(
        d - 1, 1, n, (h, h), sigma_min=0.1, sigma_max=None, generator=torch.Generator().manual_seed(0)
    )
    loop = [
        nn.Sequential(nn.Linear(d, h), nn.ReLU(), nn.Linear(h, h), nn.ReLU(), nn.Linear(h, 2))
        for _ in range(n)
    ]
    obs, act = torch.randn(rows, d - 1), torch.randn(rows, 1)

    def run_batched():
        mu, sigma = batched(obs, act, weight_grad_rows=args.batch)
        (mu.sum() + sigma.sum()).backward()

    def run_loop():
        x = torch.cat([obs, act], 1)
        total = sum(m(x).sum() for m in loop)
        total.backward()

    best = interleaved_best(
        {"batched": run_batched, "loop": run_loop}, {"batched": args.steps, "loop": args.steps}, 3
    )
    tb, tl = best["batched"], best["loop"]
    print(
        f"critic fwd+bwd, N={n}, {rows} rows: batched {tb:.0f}/s, Python loop {tl:.0f}/s -> batched/loop = {tb / tl:.2f}x"
    )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ensemble", type=int, default=5)
    p.add_argument("--hidden", type=int, default=256)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--steps", type=int, default=200, help="timed gradient steps per repeat")
    p.add_argument("--repeats", type=int, default=5, help="interleaved rounds; the best of each is kept")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--loop", action="store_true", help="also time batched vs Python-loop critics")
    p.add_argument("--no-sb3", action="store_true")
    p.add_argument("--no-bf16", action="store_true", help="skip the --matmul-precision bfloat16 rows")
    args = p.parse_args()
    from flightuq.agent.train import configure_runtime

    configure_runtime(args.threads)
    buf = fill_buffer(20_000)
    kernel, kernel_flops = matmul_kernel(args)
    kernel16, _ = matmul_kernel(args, torch.bfloat16)
    fns = {"flightuq": flightuq_step(args, buf), "matmul": kernel}
    steps = {"flightuq": args.steps, "matmul": 4 * args.steps, "sb3": args.steps}
    if not args.no_bf16:
        fns["flightuq-bf16"] = flightuq_step(args, buf, "bfloat16")
        fns["matmul-bf16"] = kernel16
        steps.update({"flightuq-bf16": args.steps, "matmul-bf16": 8 * args.steps})
    if not args.no_sb3:
        fns["sb3"] = sb3_step(args)
    best = interleaved_best(fns, steps, args.repeats)
    ours, ceiling = best["flightuq"], best["matmul"] * kernel_flops / 1e9
    hidden, other = flops_per_step(args, buf.obs_dim)
    flops = hidden + other
    print(
        f"config: N={args.ensemble} critics, {args.hidden}x{args.hidden}, batch {args.batch}, "
        f"{torch.get_num_threads()} torch thread(s), torch {torch.__version__}"
    )
    from flightuq.agent.config import auto_matmul_precision

    print(f"the default --matmul-precision auto is {auto_matmul_precision('cpu')} on this CPU")
    print(f"flightuq EnsembleSAC: {ours:.1f} gradient steps/s ({flops / 1e9:.3f} GFLOP matmul per step)")
    print(
        f"matmul ceiling: {ceiling:.1f} GFLOP/s; flightuq achieves {ours * flops / 1e9:.1f} GFLOP/s "
        f"= {100 * ours * flops / 1e9 / ceiling:.0f} % of it (goal >= 70 %)"
    )
    if not args.no_bf16:
        ours16, ceiling16 = best["flightuq-bf16"], best["matmul-bf16"] * kernel_flops / 1e9
        # The mixed step's ideal time: its hidden-layer FLOPs at the bfloat16 rate, the rest at float32's.
        ideal_s = hidden / 1e9 / ceiling16 + other / 1e9 / ceiling
        print(
            f"flightuq --matmul-precision bfloat16: {ours16:.1f} gradient steps/s = {ours16 / ours:.2f}x float32; "
            f"bfloat16 matmul ceiling {ceiling16:.0f} GFLOP/s; ideal step {1e3 * ideal_s:.2f} ms -> "
            f"{100 * ideal_s * ours16:.0f} % of the mixed ceiling"
        )
    if not args.no_sb3:
        sb3 = best["sb3"]
        sb3_flops = sb3_flops_per_step(args, buf.obs_dim)
        print(
            f"SB3 SAC does {sb3_flops / 1e9:.3f} GFLOP matmul per step (flightuq: {flops / sb3_flops:.2f}x as many) "
            f"at {sb3 * sb3_flops / 1e9:.1f} GFLOP/s = {100 * sb3 * sb3_flops / 1e9 / ceiling:.0f} % of the ceiling"
        )
        print(
            f"SB3 SAC (2 critics): {sb3:.1f} gradient steps/s -> flightuq/SB3 = {ours / sb3:.2f}x (goal >= 1.0x)"
        )
        if not args.no_bf16:
            print(f"  with --matmul-precision bfloat16: flightuq/SB3 = {best['flightuq-bf16'] / sb3:.2f}x")
    if args.loop:
        bench_loop(args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
