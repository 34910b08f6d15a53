"""Checkpoints you can trust: atomic writes, a manifest, safe loading, clear errors.

A checkpoint is one ``torch.save`` file holding only tensors, strings and numbers:

    {"format": "comanip-ckpt/1", "kind": "intent" | ..., "manifest": <JSON text>,
     "state": {name: tensor, ...}}

The manifest carries the config of the model, the data hash, the config hash and package
versions. Loading uses ``torch.load(weights_only=True)``, which never unpickles arbitrary
objects, and checks the kind before anything is built from it.
"""

from __future__ import annotations

import json
import platform
from importlib import metadata
from pathlib import Path
from typing import Any

import torch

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


def save_checkpoint(path: str | Path, kind: str, state: dict[str, Any], manifest: dict) -> Path:
    """Write atomically: a temporary file in the same folder, renamed into place."""
    full = dict(manifest)
    full.setdefault("versions", versions())
    payload = {
        "format": FORMAT,
        "kind": kind,
        "manifest": json.dumps(clean_json(full), sort_keys=True),
        "state": state,
    }
    return atomic_write(Path(path), lambda p: torch.save(payload, p))


def load_checkpoint(path: str | Path, kind: str) -> tuple[dict[str, Any], dict]:
    """(state, manifest) of a checkpoint of this kind; raises :class:`CheckpointError`."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{kind} checkpoint: no file at {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # corrupt, truncated, or not a torch file at all
        raise CheckpointError(f"{kind} checkpoint {path} cannot be read ({type(err).__name__}: "
                              f"{str(err).splitlines()[0][:200]})") from None  # fmt: skip
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{kind} checkpoint {path} is not a comanip checkpoint")
    if payload.get("kind") != kind:
        raise CheckpointError(
            f"{path} is a '{payload.get('kind')}' checkpoint, not a '{kind}' checkpoint"
        )
    return payload["state"], json.loads(payload["manifest"])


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


def resolve_artifact(cfg, checkpoint: str, cache_path, fit, what: str, say=print) -> Path:
    """The checkpoint a config names; ``auto`` means the cache, keyed by the data hash of the
    config's trial store, fitting it there first (and saying so) when it is missing."""
    if checkpoint != "auto":
        return Path(checkpoint)
    from comanip.data import resolve_store

    store = resolve_store(cfg, say=say)
    path = cache_path(cfg, store.data_hash)
    if not path.exists():
        say(f"comanip: no {what} for this data yet; fitting it into {path}")
        fit(cfg, store, path)
    return path
