"""Checkpoints you can trust: atomic writes, a manifest, safe loading, clear errors.

A checkpoint is one ``torch.save`` file holding only tensors, strings and numbers:

    {"format": "comanip-ckpt/1", "kind": "intent" | ..., "manifest": <JSON text>,
     "state": {name: tensor, ...}}

The manifest carries the config of the model, the data hash, the config hash, package
versions and the kernels that computed it (``kernels``: a fit's last bits, and so where a
long fit ends, depend on which ATen, MKL and oneDNN code paths ran; docs/models.md).
Loading uses ``torch.load(weights_only=True)``, which never unpickles arbitrary objects, and
checks the kind before anything is built from it.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import platform
from importlib import metadata
from pathlib import Path
from typing import Any

import torch

from comanip.artifacts.keys import digest
from comanip.errors import UserError
from comanip.utils import atomic_write, clean_json

FORMAT = "comanip-ckpt/1"


class CheckpointError(UserError):
    """A checkpoint is missing, corrupt, of another kind, or made for another model."""


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in ("comanip", "torch", "torchrl", "tensordict", "numpy"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "unknown"
    return out


# what picks the CPU code paths of torch's kernels (each one changes a fit's floats)
KERNEL_SETTINGS = ("ATEN_CPU_CAPABILITY", "MKL_CBWR", "ONEDNN_MAX_CPU_ISA", "OMP_NUM_THREADS",
                   "MKL_NUM_THREADS")  # fmt: skip


def cpu_name() -> str:
    """The CPU's model name (Linux), else what ``platform`` knows."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def kernels() -> dict:
    """Which kernels this process runs: the CPU, the ISA torch dispatches to, its threads, and
    the settings of :data:`KERNEL_SETTINGS` that are set."""
    return {"cpu": cpu_name(), "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "threads": torch.get_num_threads(),
            "settings": {k: os.environ[k] for k in KERNEL_SETTINGS if k in os.environ}}  # fmt: skip


def describe_kernels(kernels: dict | None) -> str:
    """One line of which kernels made a checkpoint (its manifest's ``kernels``): a fit's floats
    depend on them, so a refit on another machine may be another person (docs/models.md)."""
    if kernels is None:
        return "not recorded (a checkpoint from before kernels were)"
    pinned = ", ".join(f"{k}={v}" for k, v in kernels["settings"].items()) or "none set"
    return (f"{kernels['torch_cpu_capability']} kernels, {kernels['threads']} thread(s), "
            f"{kernels['cpu']} ({pinned})")


def _leaves(value: Any, name: str = ""):
    """(name, leaf) pairs of a nested state (dicts and lists of tensors and numbers)."""
    if isinstance(value, dict):
        for key in sorted(value, key=str):
            yield from _leaves(value[key], f"{name}/{key}" if name else str(key))
    elif isinstance(value, list | tuple):
        for k, item in enumerate(value):
            yield from _leaves(item, f"{name}/{k}")
    else:
        yield name, value


def tensor_hash(state: dict[str, Any]) -> str:
    """sha256 over the names, dtypes, shapes and bytes of every tensor of a (nested) state,
    and the other leaves' values."""
    h = hashlib.sha256()
    for name, value in _leaves(state):
        h.update(name.encode())
        if isinstance(value, torch.Tensor):
            t = value.detach().cpu().contiguous()
            h.update(f"{t.dtype}{tuple(t.shape)}".encode())
            h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
        else:
            h.update(repr(value).encode())
    return h.hexdigest()


def save_checkpoint(path: str | Path, kind: str, state: dict[str, Any], manifest: dict) -> Path:
    """Write atomically: a temporary file in the same folder, renamed into place. The manifest
    records a content hash of the tensors, checked on load."""
    full = dict(manifest)
    full.setdefault("versions", versions())
    full.setdefault("kernels", kernels())
    full["tensor_sha256"] = tensor_hash(state)
    payload = {
        "format": FORMAT,
        "kind": kind,
        "manifest": json.dumps(clean_json(full), sort_keys=True),
        "state": state,
    }
    return atomic_write(Path(path), lambda p: torch.save(payload, p))


def load_checkpoint(path: str | Path, kind: str) -> tuple[dict[str, Any], dict]:
    """(state, manifest) of a checkpoint of this kind; raises :class:`CheckpointError` for a
    missing, unreadable, foreign, altered or non-finite one."""
    path = Path(path)
    fix = "delete it (an `auto` checkpoint is then refitted) or give another path"
    if not path.is_file():
        raise CheckpointError(f"{kind} checkpoint: no file at {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:  # weights_only refused something that is not a tensor
        raise CheckpointError(f"{kind} checkpoint {path} holds objects other than tensors and "
                              f"was not loaded (safe loading); {fix}") from None  # fmt: skip
    except Exception as err:  # corrupt, truncated, empty, or not a torch file at all
        raise CheckpointError(f"{kind} checkpoint {path} cannot be read ({type(err).__name__}); "
                              f"{fix}") from None  # fmt: skip
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{kind} checkpoint {path} is not a comanip checkpoint")
    if payload.get("kind") != kind:
        raise CheckpointError(
            f"{path} is a '{payload.get('kind')}' checkpoint, not a '{kind}' checkpoint"
        )
    try:
        manifest = json.loads(payload["manifest"])
        state = payload["state"]
        if not isinstance(manifest, dict) or not isinstance(state, dict):
            raise TypeError
    except (KeyError, TypeError, ValueError):
        raise CheckpointError(f"{kind} checkpoint {path} has no valid manifest; {fix}") from None
    if "config" not in manifest:
        raise CheckpointError(f"{kind} checkpoint {path}: its manifest has no config; {fix}")
    _check_content(kind, path, state, manifest, fix)
    return state, manifest


def _check_content(kind: str, path: Path, state: dict, manifest: dict, fix: str) -> None:
    want = manifest.get("tensor_sha256")
    if want is not None and tensor_hash(state) != want:
        raise CheckpointError(f"{kind} checkpoint {path} was altered after it was written (its "
                              f"content hash does not match); {fix}")  # fmt: skip
    for name, value in state.items():  # the weights (a training state's buffer may hold any)
        weight = isinstance(value, torch.Tensor) and value.is_floating_point()
        if weight and not name.startswith("buffer/") and not torch.isfinite(value).all():
            raise CheckpointError(f"{kind} checkpoint {path}: {name} holds NaN or inf; {fix}")


def check_matches(kind: str, manifest: dict, expected: dict[str, Any]) -> None:
    """Raise naming every config key whose checkpoint value differs from the expected one."""
    saved = manifest.get("config", {})
    diffs = [
        f"{key}: checkpoint has {saved.get(key)!r}, config wants {want!r}"
        for key, want in expected.items()
        if saved.get(key) != want
    ]
    if diffs:
        raise CheckpointError(f"{kind} checkpoint was made for another model: " + "; ".join(diffs))


def check_given(value: str, key: str) -> None:
    """An explicit checkpoint path that cannot be one (missing, empty) fails at once, before a
    command builds anything else."""
    path = Path(value)
    if not path.is_file():
        raise CheckpointError(f"{key}: no file at {path}")
    if path.stat().st_size == 0:
        raise CheckpointError(f"{key}: {path} cannot be read (an empty file); delete it or give "
                              "another path")  # fmt: skip


def resolved(value: str, key: str) -> Path:
    """The path a config names for an artifact; ``auto`` must have been resolved at the top (by
    the command, or :func:`comanip.prepare`): constructors never fit or collect."""
    if str(value) == "auto":
        raise CheckpointError(
            f"{key}=auto is not resolved: commands resolve it themselves; in Python call "
            f"cfg = comanip.prepare(cfg) (or comanip.make_env(cfg, prepare=True)) first, or "
            f"give {key}=PATH"
        )
    return Path(value)


def identity(value: str, key: str, kind: str) -> str:
    """What a fitted checkpoint is, wherever it lies: its tensors' hash and its settings (the
    file's bytes also hold locations, e.g. the trial store's path, so two caches with the
    same model would key different artifacts built from it)."""
    _, manifest = load_checkpoint(resolved(value, key), kind)
    return digest({"tensors": manifest["tensor_sha256"], "config": manifest.get("config")})
