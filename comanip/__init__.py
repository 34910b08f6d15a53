"""comanip: a person and a robot moving a heavy cart together, and learning how to share it.

Public API::

    import comanip
    cfg = comanip.compose(["agent=fixed_max", "id=4"])
    cfg = comanip.prepare(cfg)                 # every ``auto`` artifact -> a cached path
    env = comanip.make_env(cfg, batch_size=64)  # or make_env(cfg, 64, prepare=True)
    td = env.rollout(10, comanip.make_policy(cfg))  # the configured controller
    single = comanip.make_env(cfg)             # one env, batch_size=[] (TorchRL's recipes)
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

__all__ = ["CONF_DIR", "CONF_PATH", "compose", "make_env", "make_plant", "make_policy", "prepare",
           "__version__"]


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


def make_env(cfg: DictConfig, batch_size: int | None = None, *, prepare: bool = False,
             record: bool | None = None, seed: int | None = None):  # fmt: skip
    """The co-manipulation env (a TorchRL ``EnvBase``) for a composed config.

    ``batch_size``: episodes simulated at once (None: a single env, ``batch_size=[]``);
    ``prepare=True`` resolves its ``auto`` artifacts (building them if needed) first; ``record``
    keeps every tick's trace; ``seed`` seeds its generator (None: fresh entropy, so copies in a
    ``SerialEnv``/``ParallelEnv`` differ; ``env.set_seed`` reseeds)."""
    from comanip.episodes.env import make_env as _make_env

    if prepare:
        cfg = _prepare(cfg)
    return _make_env(cfg, batch_size=batch_size, record=record, seed=seed)


def make_policy(cfg: DictConfig):
    """The configured controller's policy (a TensorDict module): fixed gain, ANN-only, or a
    trained DDQN agent from ``agent.checkpoint`` (resolved by :func:`prepare`)."""
    from comanip.agents.policies import make_policy as _make_policy

    return _make_policy(cfg)


def make_plant(cfg: DictConfig, dtype=None):
    """The discretized admittance + robot + cart model for a composed config (``dtype``: its
    tensors' dtype, default float32)."""
    import torch

    from comanip.sim.plant import make_plant as _make_plant

    return _make_plant(cfg, dtype=dtype or torch.float32)
