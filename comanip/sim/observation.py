"""What the agent observes: the last ``env.obs_ticks`` ticks of four channels (thesis 2.3)."""

from __future__ import annotations

from omegaconf import DictConfig

OBS_CHANNELS = ("v", "F_h", "G_H", "K_HII")


def obs_size(cfg: DictConfig) -> int:
    """Length of the agent's observation: ``env.obs_ticks`` ticks of the four channels."""
    return int(cfg.env.obs_ticks) * len(OBS_CHANNELS)
