"""Experiment tracking through TorchRL's loggers: csv (default), wandb, tensorboard, none.

wandb runs offline unless an API key is configured (``WANDB_API_KEY``) or ``logger.mode``
says otherwise, so a fresh machine without network never blocks on a login.
"""

from __future__ import annotations

import os
from pathlib import Path

from omegaconf import DictConfig


def wandb_mode(mode: str) -> str:
    if mode == "auto":
        return "online" if os.environ.get("WANDB_API_KEY") else "offline"
    return mode


def make_logger(cfg: DictConfig, run_dir: Path, exp_name: str):
    """A TorchRL logger writing under ``run_dir/logs`` (None for ``logger=none``)."""
    kind = cfg.logger.kind
    run_dir = Path(run_dir)
    if kind == "none":
        return None
    if kind == "csv":
        from torchrl.record.loggers import CSVLogger

        return CSVLogger(exp_name=exp_name, log_dir=str(run_dir / "logs"))
    if kind == "tensorboard":
        from torchrl.record.loggers import TensorboardLogger

        return TensorboardLogger(exp_name=exp_name, log_dir=str(run_dir / "logs"))
    if kind == "wandb":
        from torchrl.record.loggers import WandbLogger

        mode = wandb_mode(cfg.logger.mode)
        return WandbLogger(
            exp_name=exp_name,
            save_dir=str(run_dir / "logs"),
            project=cfg.logger.project,
            offline=mode == "offline",
        )
    raise ValueError(f"logger.kind: unknown logger '{kind}'")


def log_row(logger, prefix: str, row: dict, step: int = 0) -> None:
    if logger is None:
        return
    for key, value in row.items():
        if isinstance(value, int | float) and not isinstance(value, bool):
            logger.log_scalar(f"{prefix}/{key}", float(value), step=step)


def close_logger(logger) -> None:
    experiment = getattr(logger, "experiment", None)
    finish = getattr(experiment, "finish", None)
    if callable(finish):
        finish()
