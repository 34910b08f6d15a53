"""Small shared helpers: seeding, atomic writes, JSON that stays valid."""

from __future__ import annotations

import atexit
import csv
import io
import json
import logging
import math
import os
import random
import re
import shutil
import signal
import sys
import tempfile
import threading
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from comanip.errors import UserError

if TYPE_CHECKING:  # torch and NumPy load lazily: a command's config errors come before them
    import torch


def seed_everything(seed: int) -> None:
    """One seed for Python, NumPy and torch (the env has its own generator, seeded too)."""
    import numpy as np
    import torch

    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


class EarlyStopping:
    """Keep the weights of the best validation loss; stop after ``patience`` epochs without an
    improvement (0: never stop early)."""

    def __init__(self, patience: int, min_delta: float = 1e-5):
        self.patience, self.min_delta = int(patience), min_delta
        self.best, self.since, self.state = float("inf"), 0, None

    def step(self, loss: float, module: torch.nn.Module) -> bool:
        """Record this epoch's validation loss; True when training should stop."""
        if loss < self.best - self.min_delta:
            self.best, self.since = loss, 0
            self.state = {k: v.clone() for k, v in module.state_dict().items()}
            return False
        self.since += 1
        return bool(self.patience) and self.since >= self.patience

    def restore(self, module: torch.nn.Module) -> None:
        if self.state is not None:
            module.load_state_dict(self.state)


def clean_json(value: Any) -> Any:
    """NaN and inf are not JSON: write them as null. NumPy scalars become Python numbers."""
    if isinstance(value, dict):
        return {k: clean_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [clean_json(v) for v in value]
    if hasattr(value, "item") and type(value).__module__ == "numpy":  # a NumPy scalar
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def atomic_write(path: Path, write: Callable[[Path], None]) -> Path:
    """Write through a temporary file in the same folder, then rename into place.

    An exception mid-write removes the temporary file; a killed process cannot, so its
    temporary (named after its pid) is swept by the next write into that folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale_temporaries(path.parent)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp",
                               dir=path.parent)  # fmt: skip
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        write(tmp_path)
        os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes 0600; results are for colleagues
        os.replace(tmp_path, path)
    finally:
        tmp_path.unlink(missing_ok=True)
    return path


def check_writable(folder: Path) -> None:
    """Fail before a long computation, not after it: make ``folder`` and write a probe into
    it (raises the disk's ``OSError``: read-only, no permission)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    fd, probe = tempfile.mkstemp(prefix=f".probe.{os.getpid()}.", suffix=".tmp", dir=folder)
    os.close(fd)
    os.unlink(probe)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def sweep_stale_temporaries(folder: Path) -> list[Path]:
    """Remove the temporaries (files, or a store's folders) of writers that no longer run:
    ``.NAME.PID.XXXX.tmp``, the form every writer here uses."""
    removed = []
    for tmp in Path(folder).glob(".*.tmp"):
        parts = tmp.name.split(".")
        pid = int(parts[-3]) if len(parts) >= 4 and parts[-3].isdigit() else None
        if pid is None or pid == os.getpid() or _alive(pid) or tmp.is_symlink():
            continue
        if tmp.is_dir():
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            tmp.unlink(missing_ok=True)
        removed.append(tmp)
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def csv_text(rows: Iterable[Mapping], columns: list[str] | None = None) -> str:
    """Rows as CSV (``columns``: which, in order; default the first row's); NaN as empty."""
    rows = list(rows)
    columns = columns or list(rows[0].keys())
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: _csv_cell(r.get(k)) for k in columns})
    return buf.getvalue()


def _csv_cell(value):
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    return value


def write_json(path: Path, obj: Any) -> Path:
    text = json.dumps(clean_json(obj), indent=2, sort_keys=False) + "\n"
    return atomic_write(path, lambda p: p.write_text(text))


def run_command(run: Callable[..., Any], cfg) -> Any:
    """Body of every ``python -m comanip.<command>``: run into the Hydra run dir; a user error
    (bad config value, bad data, bad checkpoint) or a disk that refuses (read-only, full, no
    permission) prints one clear line and exits with 2.

    A wandb key given as ``logger.api_key`` moves into the environment before anything runs
    and is scrubbed from the config and from what Hydra wrote into the run dir."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    hydra_cfg = HydraConfig.get()
    run_dir = Path(hydra_cfg.runtime.output_dir)
    folders = [run_dir]
    if hydra_cfg.mode == RunMode.MULTIRUN:  # (resolving the sweep dir would make it)
        folders.append(Path(hydra_cfg.sweep.dir))
    for banner in ("torchrl", "matplotlib"):  # their INFO banners are not ours
        logging.getLogger(banner).setLevel(logging.WARNING)
    log = logging.getLogger("comanip")
    log.info("%s: run dir %s", hydra_cfg.job.name, run_dir)
    try:
        cfg = take_secrets(cfg, folders)
        result = run(cfg, run_dir)
        say_outputs(hydra_cfg.job.name, run_dir)
        return result
    except UserError as err:
        fail(str(err))
    except OSError as err:
        fail(describe_os_error(err))


def say_outputs(command: str, run_dir: Path, most: int = 10) -> str:
    """The last line of every command: where it wrote and what (on the console and in the job
    log, through Hydra's logging)."""
    names = sorted(p.name + ("/" if p.is_dir() else "") for p in Path(run_dir).iterdir()
                   if not p.name.startswith(".") and not p.name.endswith(".log"))  # fmt: skip
    shown = ", ".join(names[:most]) + (f", ... ({len(names)} in all)" if len(names) > most else "")
    line = f"{command}: wrote {run_dir}" + (f": {shown}" if names else "")
    logging.getLogger("comanip").info("%s", line)
    return line


class Terminated(KeyboardInterrupt):
    """SIGTERM (a batch scheduler's pre-emption): handled wherever Ctrl-C is (the robot is
    stopped, training saves its state), then exit status 143."""


def _on_sigterm(signum, frame) -> None:
    raise Terminated("terminated")


def _interrupt_again(previous: Callable[[Any], None]) -> Callable[[Any], None]:
    """Python drops an exception raised in a finalizer or a weakref callback (an import's module
    lock has one): a Ctrl-C or SIGTERM that lands there would be lost and the command run on.
    Such an interrupt is sent again 10 ms later, from a timer thread, so it arrives outside."""

    def hook(unraisable: Any) -> None:
        if not isinstance(unraisable.exc_value, KeyboardInterrupt):
            previous(unraisable)
            return
        sig = signal.SIGTERM if isinstance(unraisable.exc_value, Terminated) else signal.SIGINT
        threading.Timer(0.01, os.kill, (os.getpid(), sig)).start()

    return hook


def entry(main: Callable[[], Any], before: Callable[[], Any] | None = None) -> None:
    """``python -m comanip.<command>``: the overrides checked first (a misspelt key or option
    is one line, exit status 2, before the heavy imports), then ``before`` (registering the
    schemas), then the command. Ctrl-C and SIGTERM end in one line (what was saved, how to
    resume) and exit status 130 / 143, wherever they arrive (Hydra's config loading
    included), never in a traceback."""
    from comanip.config import ConfigError, check_overrides

    signal.signal(signal.SIGTERM, _on_sigterm)
    sys.unraisablehook = _interrupt_again(sys.unraisablehook)
    try:
        try:
            check_overrides(sys.argv[1:])
        except ConfigError as err:
            fail(str(err))
        if before is not None:
            before()
        main()
    except KeyboardInterrupt as stop:
        said = str(stop.args[0]) if stop.args else ""
        default = "terminated" if isinstance(stop, Terminated) else "interrupted"
        print(f"comanip: {said if said and said != default else default}", file=sys.stderr)
        # the exit handlers (multiprocessing's cleanup, logging), then os._exit: an interrupt
        # that lands inside a half-done import of torch once made the interpreter's own
        # finalization end with SIGINT (status -2) although the interrupt was handled
        atexit._run_exitfuncs()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(143 if isinstance(stop, Terminated) else 130)


def fail(message: str) -> None:
    """One line on stderr (secrets redacted), exit status 2."""
    print(f"error: {redact(message.strip())}", file=sys.stderr)
    sys.exit(2)


def describe_os_error(err: OSError) -> str:
    """``cannot write PATH: Read-only file system`` rather than a traceback."""
    where = f" {err.filename}" if err.filename else ""
    reason = err.strerror or type(err).__name__
    return f"the disk refused{where}: {reason}"


def excerpt(value: Any, limit: int = 40, quote: bool = True) -> str:
    """A short, printable excerpt of a value from a user's file, for an error message: never
    the whole cell (it may be a secret or a whole file)."""
    text = str(value)
    short = "".join(ch if ch.isprintable() else "?" for ch in text[:limit])
    short += "..." if len(text) > limit else ""
    return repr(short) if quote else short


_SECRET_NAME = re.compile(r"KEY|TOKEN|SECRET|PASSW", re.IGNORECASE)


def redact(message: str) -> str:
    """The message with the values of secret-looking environment variables blanked out."""
    for name, value in os.environ.items():
        if len(value) >= 8 and _SECRET_NAME.search(name) and value in message:
            message = message.replace(value, REDACTED)
    return message


REDACTED = "<redacted>"


def take_secrets(cfg, folders: list[Path]):
    """Move ``logger.api_key`` into ``WANDB_API_KEY``, redact it in ``cfg`` and in the YAML
    files Hydra wrote under ``folders`` (``.hydra/``, ``multirun.yaml``)."""
    from omegaconf import OmegaConf, open_dict

    key = OmegaConf.select(cfg, "logger.api_key")
    if not key or key == REDACTED:
        return cfg
    os.environ["WANDB_API_KEY"] = str(key)
    sys.argv[:] = [a.replace(str(key), REDACTED) for a in sys.argv]  # wandb records argv
    with open_dict(cfg):
        cfg.logger.api_key = REDACTED
    for folder in folders:
        files = [*folder.glob(".hydra/*.yaml"), *folder.glob("multirun.yaml")]
        for f in files if folder.is_dir() else []:
            text = f.read_text()
            if str(key) in text:
                atomic_write(f, lambda p, t=text: p.write_text(t.replace(str(key), REDACTED)))
    return cfg
