"""Experiment tracking through TorchRL's loggers: csv (default), wandb, tensorboard, none.

wandb runs offline unless an API key is configured (``WANDB_API_KEY``) or ``logger.mode``
says otherwise, so a fresh machine without network never blocks on a login.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from importlib.util import find_spec
from pathlib import Path

from omegaconf import DictConfig

from comanip.config import component, require, schema
from comanip.utils import atomic_write, csv_text


def wandb_mode(mode: str) -> str:
    if mode == "auto":
        return "online" if os.environ.get("WANDB_API_KEY") else "offline"
    return mode


def make_logger(cfg: DictConfig, run_dir: Path, exp_name: str):
    """A TorchRL logger writing under ``run_dir/logs`` (None for ``logger=none``)."""
    return component(cfg, "logger").build(Path(run_dir) / "logs", exp_name)


def log_row(logger, prefix: str, row: dict, step: int = 0) -> None:
    if logger is None:
        return
    for key, value in row.items():
        if isinstance(value, int | float) and not isinstance(value, bool):
            logger.log_scalar(f"{prefix}/{key}", float(value), step=step)


def log_rows(logger, prefix: str, rows: list[dict]) -> None:
    """A table of rows (an evaluation): one ``PREFIX.csv`` beside a CSV logger's scalars, one
    step per row in a tracker (wandb, tensorboard)."""
    if logger is None or not rows:
        return
    from torchrl.record.loggers import CSVLogger

    if isinstance(logger, CSVLogger):  # its scalars would be one file of one row per column
        columns = list(dict.fromkeys(k for r in rows for k in r))
        path = Path(logger.experiment.log_dir) / f"{prefix}.csv"
        atomic_write(path, lambda p: p.write_text(csv_text(rows, columns)))
        return
    for step, row in enumerate(rows):
        log_row(logger, prefix, row, step=step)


def close_logger(logger) -> None:
    experiment = getattr(logger, "experiment", None)
    finish = getattr(experiment, "finish", None)
    if callable(finish):
        finish()


# --------------------------------------------------------------------------- schemas
@dataclass
class LoggerConfig:
    """What every logger option has: the run's name in the tracker."""

    kind: str = "csv"
    project: str = "comanip"

    def validate(self) -> None:
        kind = type(self).kind
        require(self.kind == kind, "kind", f"must be '{kind}' for this schema")


@schema("logger", "csv")
@dataclass
class CSVLoggerConfig(LoggerConfig):
    kind: str = "csv"

    def build(self, log_dir: Path, exp_name: str):
        from torchrl.record.loggers import CSVLogger

        return CSVLogger(exp_name=exp_name, log_dir=str(log_dir))


@schema("logger", "tensorboard")
@dataclass
class TensorboardLoggerConfig(LoggerConfig):
    kind: str = "tensorboard"

    def validate(self) -> None:
        super().validate()
        require(find_spec("tensorboard") is not None, "kind",
                "logger=tensorboard needs the tensorboard extra: pip install -e \".[tensorboard]\" "
                "(or pip install tensorboard)")  # fmt: skip

    def build(self, log_dir: Path, exp_name: str):
        from torchrl.record.loggers import TensorboardLogger

        return TensorboardLogger(exp_name=exp_name, log_dir=str(log_dir))


@schema("logger", "wandb")
@dataclass
class WandbLoggerConfig(LoggerConfig):
    kind: str = "wandb"
    mode: str = "auto"  # auto = offline unless WANDB_API_KEY is set
    api_key: str | None = None  # moved into WANDB_API_KEY and redacted at start

    def validate(self) -> None:
        super().validate()
        require(self.mode in ("auto", "online", "offline"), "mode", "auto|online|offline")

    def build(self, log_dir: Path, exp_name: str):
        from torchrl.record.loggers import WandbLogger

        return WandbLogger(exp_name=exp_name, save_dir=str(log_dir), project=self.project,
                           offline=wandb_mode(self.mode) == "offline")  # fmt: skip


@schema("logger", "none")
@dataclass
class NoLoggerConfig(LoggerConfig):
    kind: str = "none"

    def build(self, log_dir: Path, exp_name: str) -> None:
        return None
