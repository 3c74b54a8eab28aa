"""The agent learns toy tasks whose optimal action is known, in seconds, and the trainer stores what they
need: a one-step task with a state-dependent reward peak, and a task with a terminal action that pays now
but must not be bootstrapped through. A sign error in the actor, the entropy tuning or the terminal mask
fails them (the target's formula itself: test_agent_math)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

from flightuq.agent.config import AgentConfig, TrainConfig
from flightuq.agent.train import Trainer

torch.set_num_threads(1)


class ToyVectorEnv(gym.vector.VectorEnv):
    """M copies of a small task with next-step autoreset (as the kinematic vector env).

    "peak": one-step episodes from s ~ U(-1, 1); r = 1 - 4 (a - 0.5 s)^2, so pi*(s) = 0.5 s.
    "cliff": s = 0.5 always; a > 0.5 ends the episode (terminated) with r = 3, any other a pays 1 - a^2 and
        the episode goes on, truncated after `horizon` decisions. With gamma = 0.8 going on is worth
        1 / (1 - 0.8) = 5 > 3, so pi* = 0; bootstrapping through the terminal state would make ending worth
        3 + 0.8 * 15 = 15 > 13 and the agent would end it.
    Every real transition's (terminated, truncated) is kept in `flags`, in the order the trainer stores them.
    """

    metadata: dict[str, Any] = {"autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP}  # noqa: RUF012

    def __init__(self, task: str, num_envs: int = 4, horizon: int = 10) -> None:
        self.task, self.num_envs, self.horizon = task, num_envs, horizon
        self.single_observation_space = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self.flags: list[tuple[bool, bool]] = []

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[np.ndarray, dict]:
        self.rng = np.random.default_rng(seed)
        self.t = np.zeros(self.num_envs, dtype=int)
        self.ending = np.zeros(self.num_envs, dtype=bool)
        self.s = self._start(self.num_envs)
        return self.s[:, None].copy(), {}

    def _start(self, n: int) -> np.ndarray:
        return self.rng.uniform(-1, 1, n) if self.task == "peak" else np.full(n, 0.5)

    def step(self, actions: np.ndarray):
        a = np.asarray(actions, dtype=np.float64)[:, 0]
        if self.task == "peak":
            reward = 1.0 - 4.0 * (a - 0.5 * self.s) ** 2
            terminated = np.ones(self.num_envs, dtype=bool)
        else:
            terminated = a > 0.5
            reward = np.where(terminated, 3.0, 1.0 - a**2)
        self.t += 1
        truncated = ~terminated & (self.t >= self.horizon)
        resetting = self.ending
        reward[resetting] = 0.0
        terminated[resetting] = truncated[resetting] = False
        self.t[resetting] = 0
        self.s[resetting] = self._start(int(resetting.sum()))
        self.flags.extend(zip(terminated[~resetting], truncated[~resetting], strict=True))
        self.ending = terminated | truncated
        return self.s[:, None].astype(np.float32), reward.astype(np.float32), terminated, truncated, {}


def toy_config(total: int, **agent_kw) -> TrainConfig:
    agent = dict(
        ensemble_size=3,
        hidden_sizes=(32, 32),
        batch_size=64,
        gamma=0.8,
        actor_lr=3e-3,
        critic_lr=3e-3,
        entropy_lr=3e-3,
        learning_starts=200,
        updates_per_step=1.0,
        matmul_precision="float32",
    )
    agent.update(agent_kw)
    return TrainConfig(
        env_id="toy",
        num_envs=4,
        total_steps=total,
        checkpoint_interval=10**9,
        log_interval=500,
        progress=False,
        agent=AgentConfig(**agent),
    )


def train_toy(tmp_path, task: str, total: int) -> Trainer:
    trainer = Trainer(toy_config(total), tmp_path / task, env=ToyVectorEnv(task), say=lambda _: None)
    trainer.run()
    return trainer


def deterministic(trainer: Trainer, s: np.ndarray) -> np.ndarray:
    return trainer.agent.act(s[:, None].astype(np.float32), deterministic=True)[:, 0]


def test_learns_a_state_dependent_reward_peak(tmp_path):
    trainer = train_toy(tmp_path, "peak", 1000)
    s = np.linspace(-0.9, 0.9, 7)
    np.testing.assert_allclose(deterministic(trainer, s), 0.5 * s, atol=0.1)
    # With the policy concentrated, the tuning has brought the entropy coefficient down from 1.
    assert float(trainer.agent.log_entropy_coef.detach().exp()) < 0.4


def test_does_not_bootstrap_through_the_terminal_action(tmp_path):
    trainer = train_toy(tmp_path, "cliff", 1000)
    action = deterministic(trainer, np.array([0.5]))[0]
    assert abs(action) < 0.25, action
    # The critic values going on at gamma = 0.8 (about 5), not ending (3) nor a bootstrapped end (15).
    q = trainer.agent.critic(torch.tensor([[0.5]]), torch.tensor([[0.0]]))[0].mean().item()
    assert 4.0 < q < 6.0


def test_trainer_stores_terminated_so_that_truncation_bootstraps(tmp_path):
    env = ToyVectorEnv("cliff", horizon=5)
    trainer = Trainer(toy_config(400, learning_starts=400), tmp_path / "flags", env=env, say=lambda _: None)
    trainer.run()
    flags = np.array(env.flags)
    assert len(flags) == len(trainer.buffer) == trainer.step
    stored = trainer.buffer.stored("terminated")
    np.testing.assert_array_equal(stored, flags[:, 0].astype(np.float32))
    # Both kinds of episode end occurred, and truncated ones are stored as not terminated.
    assert flags[:, 0].sum() > 10 and flags[:, 1].sum() > 10
    assert not stored[flags[:, 1]].any()


@pytest.mark.parametrize("task", ["peak", "cliff"])
def test_toy_env_rewards(task):
    env = ToyVectorEnv(task, num_envs=3)
    obs, _ = env.reset(seed=0)
    _, reward, terminated, _, _ = env.step(np.array([[0.0], [0.4], [0.9]], dtype=np.float32))
    if task == "peak":
        np.testing.assert_allclose(
            reward, 1 - 4 * (np.array([0.0, 0.4, 0.9]) - 0.5 * obs[:, 0]) ** 2, rtol=1e-6
        )
        assert terminated.all()
    else:
        np.testing.assert_allclose(reward, [1.0, 1 - 0.16, 3.0], rtol=1e-6)
        assert terminated.tolist() == [False, False, True]
