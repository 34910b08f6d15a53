"""The Gymnasium adapter passes the checker, its actions act and its episodes repeat by seed
(SB3 trains on it in test_recipes)."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import comanip.gym  # noqa: F401  (registers comanip/CoManip-v0)


@pytest.fixture
def env(intent_checkpoint):
    e = gymnasium.make("comanip/CoManip-v0", overrides=["id=4",
                       f"intent.checkpoint={intent_checkpoint}"])  # fmt: skip
    yield e
    e.close()


def test_env_passes_the_gymnasium_checker(env):
    check_env(env.unwrapped, skip_render_check=True)
    assert env.action_space.n == 5
    obs, _ = env.reset(seed=1)
    assert obs.shape == (40,) and obs.dtype == np.float32


def test_an_episode_ends_and_seeds_repeat(env):
    rewards = []
    for _ in range(2):
        obs, _ = env.reset(seed=7)
        total, done, steps = 0.0, False, 0
        while not done:
            obs, r, terminated, truncated, info = env.step(2)
            total += r
            done = terminated or truncated
            steps += 1
        rewards.append(total)
        assert info["success"] and terminated and steps < 47
    assert rewards[0] == rewards[1]


def _episode(env, action: int) -> tuple[float, list[float]]:
    env.reset(seed=3)
    total, gains, done = 0.0, [], False
    while not done:
        _, r, terminated, truncated, info = env.step(action)
        total, done = total + r, terminated or truncated
        gains.append(info["G_H"])
    return total, gains


def test_actions_act_by_default(env):
    """The adapter's default controller is adaptive: different actions, different episodes."""
    r0, g0 = _episode(env, 0)
    r4, g4 = _episode(env, 4)
    assert env.unwrapped.cfg.agent.kind == "ann"
    assert g0 != g4 and r0 != r4


def test_a_fixed_agent_is_refused_since_it_would_ignore_the_actions(intent_checkpoint):
    from comanip.config import ConfigError

    with pytest.raises(ConfigError, match="pins G_H"):
        gymnasium.make("comanip/CoManip-v0", overrides=["agent=fixed_nom",
                       f"intent.checkpoint={intent_checkpoint}"])  # fmt: skip
