"""Cache keys derived from the schemas, never listed by hand.

Every field of a config schema changes the artifacts built from its section unless the field
says otherwise in its metadata (``comanip.config.NOT_IN_KEY`` / ``USE_ONLY``):

    checkpoint: str = field(default="auto", metadata=NOT_IN_KEY)  # where it is, not what it is
    xi_0: float = field(default=0.2, metadata=USE_ONLY)           # how a fitted model is used
    unparked_penalty: float = field(default=0.0, metadata=KEY_UNLESS_DEFAULT)  # added later

``NOT_IN_KEY`` fields change no artifact; ``USE_ONLY`` fields do not change the fitted model of
their section but do change what is built with it downstream (an agent trained against the
learned person depends on how that person is simulated). ``KEY_UNLESS_DEFAULT`` fields
(added after artifacts were cached, their default the old behaviour) enter the key only when
set otherwise; ``key_unless(old)`` fields (whose default changed) only when not at ``old``,
the value earlier artifacts were cached at; ``USE_WITH_COMPILE`` fields only when their
section's ``compile`` switch is on.
So a new schema field is in every key by default: forgetting to mark it costs
a refit, never a stale artifact.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import fields
from typing import Any

from omegaconf import DictConfig, OmegaConf

from comanip.config import schema_of as _schema_of

FIT = ("fit",)  # the fitted artifact of a section
USE = ("fit", "use")  # what is built with it


def schema_of(cfg: DictConfig, section: str) -> type:
    """The dataclass schema a composed section was built from."""
    return _schema_of(cfg[section], section)


def key_fields(schema: type, levels: tuple[str, ...] = FIT) -> list[str]:
    return [f.name for f in fields(schema) if f.metadata.get("key", "fit") in levels]


def section_key(cfg: DictConfig, section: str, levels: tuple[str, ...] = FIT) -> dict[str, Any]:
    """The values of a section's key fields (a ``KEY_UNLESS_DEFAULT`` field only when it is
    not at its default)."""
    node = OmegaConf.to_container(cfg[section], resolve=True)
    schema = schema_of(cfg, section)
    return {name: node[name] for name in key_fields(schema, levels)
            if not _left_out(schema, name, node)}  # fmt: skip


def changed_fields(cfg: DictConfig, section: str, levels: tuple[str, ...] = FIT) -> dict[str, Any]:
    """The key fields of a section that differ from its schema's defaults: how a section
    joins a key that artifacts were cached under before it (at its defaults, the key is the
    old one)."""
    defaults = OmegaConf.to_container(OmegaConf.structured(schema_of(cfg, section)))
    return {k: v for k, v in section_key(cfg, section, levels).items() if v != defaults[k]}


def _left_out(schema: type, name: str, node: dict) -> bool:
    """A field at its added default, or one that matters only with a switch that is off."""
    f = schema.__dataclass_fields__[name]
    if "only_with" in f.metadata and not node[f.metadata["only_with"]]:
        return True
    if "unless" in f.metadata:  # a changed default: out at the value artifacts were cached at
        return node[name] == f.metadata["unless"]
    return bool(f.metadata.get("unless_default")) and node[name] == f.default


def digest(parts: Any) -> str:
    text = json.dumps(parts, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]
