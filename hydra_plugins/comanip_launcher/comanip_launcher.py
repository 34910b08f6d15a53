"""comanip's default Hydra launcher: the basic (sequential, in-process) launcher, except that a
sweep goes on past a failed job.

Hydra's own basic launcher stops a ``-m`` sweep at the first job whose config does not compose
(``id=5``) and lets a job's ``sys.exit(2)`` end the whole process. Here every job runs; a failed
one is reported in one line (``job #1 (id=5) failed: id: must be one of (4, 6), got 5``), and
the command then exits with the number of failed jobs as its status (0: all ran). The exit
comes at the end of the launched batch: with Hydra's basic sweeper that is the whole sweep
(its ``max_batch_size`` is unset by default).
"""

import logging
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from hydra.core.config_store import ConfigStore
from hydra.core.utils import (
    JobReturn,
    JobStatus,
    configure_log,
    filter_overrides,
    run_job,
    setup_globals,
)
from hydra.plugins.launcher import Launcher
from omegaconf import DictConfig, open_dict

log = logging.getLogger(__name__)


class JobFailed(Exception):
    """A job ended with a non-zero ``sys.exit`` (a one-line user error, already printed)."""


@dataclass
class ComanipLauncherConf:
    _target_: str = "hydra_plugins.comanip_launcher.comanip_launcher.ComanipLauncher"


ConfigStore.instance().store(group="hydra/launcher", name="comanip", node=ComanipLauncherConf,
                             provider="comanip")  # fmt: skip


class ComanipLauncher(Launcher):
    def __init__(self) -> None:
        super().__init__()
        self.config = self.task_function = self.hydra_context = None

    def setup(self, *, hydra_context, task_function, config: DictConfig) -> None:
        self.config, self.hydra_context, self.task_function = config, hydra_context, task_function

    def launch(self, job_overrides: Sequence[Sequence[str]],
               initial_job_idx: int) -> Sequence[JobReturn]:  # fmt: skip
        setup_globals()
        configure_log(self.config.hydra.hydra_logging, self.config.hydra.verbose)
        Path(str(self.config.hydra.sweep.dir)).mkdir(parents=True, exist_ok=True)
        log.info(f"Launching {len(job_overrides)} jobs locally")
        runs, failed = [], []
        for k, overrides in enumerate(job_overrides):
            idx = initial_job_idx + k
            label = " ".join(filter_overrides(overrides))
            log.info(f"\t#{idx} : {label}")
            ret = self._run_one(idx, list(overrides))
            if ret.status == JobStatus.FAILED:
                failed.append(f"job #{idx} ({label}) failed: {_reason(ret._return_value)}")
                print(f"error: {failed[-1]}", file=sys.stderr)
            runs.append(ret)
            configure_log(self.config.hydra.hydra_logging, self.config.hydra.verbose)
        if failed:
            print(f"error: {len(failed)} of {len(runs)} jobs failed; the others ran",
                  file=sys.stderr)  # fmt: skip
            sys.exit(min(len(failed), 125))
        return runs

    def _run_one(self, idx: int, overrides: list[str]) -> JobReturn:
        try:
            cfg = self.hydra_context.config_loader.load_sweep_config(self.config, overrides)
        except Exception as err:  # the job's config does not compose: the job fails, not all
            ret = JobReturn(overrides=overrides, status=JobStatus.FAILED)
            ret.return_value = err
            return ret
        with open_dict(cfg):
            cfg.hydra.job.id = idx
            cfg.hydra.job.num = idx
        return run_job(hydra_context=self.hydra_context, task_function=_exits_as_errors(
            self.task_function), config=cfg, job_dir_key="hydra.sweep.dir",
            job_subdir_key="hydra.sweep.subdir")  # fmt: skip


def _exits_as_errors(task_function):
    def task(cfg):
        try:
            return task_function(cfg)
        except SystemExit as stop:
            if stop.code not in (None, 0):
                raise JobFailed(f"exit status {stop.code} (its error is printed above)") from None
            return None

    return task


def _reason(err) -> str:
    text = str(err).strip().splitlines()
    return (text[-1] if text else type(err).__name__)[:300]
