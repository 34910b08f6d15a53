"""The env for Gymnasium users: ``gymnasium.make("comanip/CoManip-v0")``.

One Gymnasium episode is one episode of the batched TorchRL env at batch 1: a step is one
decision (``env.decision_ticks`` control ticks), the action one of ``Discrete(len(
env.multipliers))`` multipliers of K_HII, the observation the last ``env.obs_ticks`` ticks of
(v, F_h, G_H, K_HII) as a float32 ``Box``, the reward -(w P + (1 - w) J) of the chunk.
``terminated`` when the cart is parked, ``truncated`` at the time limit. Configure it with
Hydra overrides::

    env = gymnasium.make("comanip/CoManip-v0", overrides=["id=4", "human=cvae"])

The actions are what a learning agent would choose, so the controller around them is the
adaptive one (``agent=ann`` and its intent estimator, unless the overrides name another
adaptive agent); a fixed-gain agent (``agent=fixed_*``) pins ``G_H`` and would ignore every
action, so it is refused.
Missing artifacts (the trial store, the intent estimator, ...) are built on first use.
"""

from __future__ import annotations

import gymnasium
import numpy as np
import torch
from gymnasium import spaces

import comanip
from comanip.config import ConfigError, component
from comanip.sim.observation import obs_size

ENV_ID = "comanip/CoManip-v0"
DEFAULT = ()
ACTING = "agent=ann"  # the agent's multiplier acts on the intent-driven schedule


class CoManipGymEnv(gymnasium.Env):
    metadata = {"render_modes": []}

    def __init__(self, overrides: list[str] | tuple[str, ...] = DEFAULT, cfg=None):
        super().__init__()
        self.cfg = cfg if cfg is not None else comanip.compose([ACTING, *overrides])
        if component(self.cfg, "agent").pinned_gain(self.cfg) is not None:
            raise ConfigError("agent", f"agent=fixed_{self.cfg.agent.gain} pins G_H: the "
                              "Gymnasium env's actions would do nothing; leave agent out (the "
                              "adaptive agent=ann is the default)")  # fmt: skip
        self._env = comanip.make_env(self.cfg, batch_size=1, prepare=True)
        n_obs = obs_size(self.cfg)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(n_obs,), dtype=np.float32)
        self.action_space = spaces.Discrete(len(self.cfg.env.multipliers))
        self._td = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._env.rng.manual_seed(int(seed))
        self._td = self._env.reset()
        return self._obs(), {}

    def step(self, action):
        if self._td is None:
            raise RuntimeError("call reset() before step()")
        td = self._td.set("action", torch.tensor([int(action)]))
        out = self._env.step(td)["next"]
        self._td = out
        terminated = bool(out["terminated"][0, 0])
        truncated = bool(out["truncated"][0, 0])
        info = {"success": bool(out["success"][0]), "G_H": float(out["G_H"][0]),
                "effort": float(out["P"][0]), "jerk": float(out["J"][0])}  # fmt: skip
        return self._obs(), float(out["reward"][0, 0]), terminated, truncated, info

    def _obs(self) -> np.ndarray:
        return self._td["obs"][0].numpy().astype(np.float32)


def register() -> None:
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="comanip.gym:CoManipGymEnv")


register()
