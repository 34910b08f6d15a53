"""comanip: a person and a robot moving a heavy cart together, and learning how to share it.

Public API::

    import comanip
    cfg = comanip.compose(["agent=fixed_max", "id=4"])
    cfg = comanip.prepare(cfg)                 # every ``auto`` artifact -> a cached path
    env = comanip.make_env(cfg, batch_size=64)  # or make_env(cfg, 64, prepare=True)
    plant = comanip.make_plant(cfg)

Constructors never fit or collect anything: an unresolved ``auto`` is refused with a message
naming the key. ``prepare`` (which every command calls first) builds what is missing.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from omegaconf import DictConfig

__version__ = "0.1.0"
# the Hydra configs: conf/ at the top of the repository, installed as the package comanip.conf
CONF_PATH = "pkg://comanip.conf"
CONF_DIR = Path(str(files("comanip.conf")))

__all__ = ["CONF_DIR", "CONF_PATH", "compose", "make_env", "make_plant", "prepare", "__version__"]


def compose(overrides: list[str] | None = None, *, check: bool = True) -> DictConfig:
    """Compose the package's own configs with Hydra overrides, no Hydra app needed.

    With ``check`` the value rules are enforced too (see :func:`comanip.config.validate`).
    """
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from comanip import components
    from comanip.config import validate

    components.load()
    if GlobalHydra.instance().is_initialized():  # inside one of our commands: same configs
        cfg = hydra_compose(config_name="config", overrides=list(overrides or []))
    else:
        with initialize_config_dir(str(CONF_DIR), version_base="1.3", job_name="comanip"):
            cfg = hydra_compose(config_name="config", overrides=list(overrides or []))
    if check:
        validate(cfg)
    return cfg


def prepare(cfg: DictConfig, say=print) -> DictConfig:
    """``cfg`` with every ``auto`` artifact it uses resolved to a cached path, building what is
    missing first (the trial store, reward scalers, intent estimator, learned person, agent)."""
    return _prepare(cfg, say=say)


def _prepare(cfg: DictConfig, say=print) -> DictConfig:
    from comanip.stages.resolve import prepare as resolve

    return resolve(cfg, say=say)


def make_env(cfg: DictConfig, batch_size: int = 1, *, prepare: bool = False, **kwargs):
    """The batched co-manipulation env (a TorchRL ``EnvBase``) for a composed config; with
    ``prepare=True`` its ``auto`` artifacts are resolved (built if needed) first."""
    from comanip.episodes.env import make_env as _make_env

    if prepare:
        cfg = _prepare(cfg)
    return _make_env(cfg, batch_size=batch_size, **kwargs)


def make_plant(cfg: DictConfig):
    """The discretized admittance + robot + cart model for a composed config."""
    from comanip.sim.plant import make_plant as _make_plant

    return _make_plant(cfg)
