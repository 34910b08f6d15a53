"""Every config group option and experiment composes and instantiates; bad values name the key."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from hydra.errors import ConfigCompositionException, MissingConfigException
from omegaconf import OmegaConf

import comanip
from comanip import CONF_DIR
from comanip.config import COMPONENT_GROUPS, SCHEMAS, Config, ConfigError, validate
from comanip.episodes.env import make_env
from comanip.humans.cvae import learned

GROUPS = sorted(p.name for p in CONF_DIR.iterdir() if p.is_dir())
OPTIONS = [(g, f.stem) for g in GROUPS for f in sorted((CONF_DIR / g).glob("*.yaml"))]
# options that need a value the user must give
REQUIRED = {
    ("source", "csv"): ["source.path=recorded_trials", "reward.scalers=none"],  # no store here
    ("source", "store"): ["reward.scalers=none"],
    ("robot", "ur_rtde"): ["robot.host=10.0.0.2"],
    ("sensor", "netft"): ["sensor.host=10.0.0.3"],
}


def test_required_groups_exist():
    for group in (
        "plant",
        "task",
        "human",
        "agent",
        "env",
        "eval",
        "logger",
        "paths",
        "experiment",
    ):
        assert group in GROUPS


@pytest.mark.parametrize(("group", "option"), OPTIONS, ids=[f"{g}={o}" for g, o in OPTIONS])
def test_every_option_composes_and_instantiates(
    compose_cfg, intent_checkpoint, person_checkpoint, group, option
):
    # trained artifacts come from checkpoints here, not from fitting them in the cache
    extra = [*REQUIRED.get((group, option), []), f"intent.checkpoint={intent_checkpoint}"]
    cfg = compose_cfg([f"{group}={option}", *extra])
    if learned(cfg):  # an option that brings the learned person (cvae, population, ddqn, ...)
        shape = option if group == "human" and cfg.human.kind == "cvae" else "cvae"
        cfg = compose_cfg([f"{group}={option}", *extra,
                           f"human.checkpoint={person_checkpoint(shape)}"])  # fmt: skip
    obj = validate(cfg)
    assert isinstance(obj, Config)
    env = make_env(comanip.prepare(cfg), batch_size=2)
    td = env.reset()
    assert td["obs"].shape == (2, cfg.env.obs_ticks * 4)


OTHERS = [(g, o) for g, o in OPTIONS if g != "agent"]


@pytest.mark.parametrize(("group", "option"), OTHERS, ids=[f"{g}={o}" for g, o in OTHERS])
def test_ddqn_composes_with_every_other_option(group, option):
    """agent=ddqn brings the ANN estimator and the learned person; any other group's option
    (and an explicit person) still composes and validates with it."""
    cfg = comanip.compose(["agent=ddqn", f"{group}={option}", *REQUIRED.get((group, option), [])])
    obj = validate(cfg)
    assert obj.agent.kind == "ddqn"
    if group in ("human", "intent"):  # the command line wins over the agent's choice
        assert option.startswith(cfg[group].kind)  # cvae_fixed_gain: a cvae
    elif group != "experiment":
        assert cfg.human.kind == "cvae" and cfg.intent.kind == "ann"


def test_reward_w_auto_and_scalers():
    assert validate(comanip.compose(["reward.w=auto"])).reward.w == "auto"
    with pytest.raises(ConfigError, match="reward.w"):
        comanip.compose(["reward.w=auto", "reward.scalers=none"])
    with pytest.raises(ConfigError, match="reward.w"):
        comanip.compose(["reward.w=often"])


@pytest.mark.parametrize("group", sorted(SCHEMAS))
def test_every_registry_schema_has_an_option(group):
    """The registry and the YAML files agree: each schema is used by at least one option."""
    texts = [f.read_text() for f in (CONF_DIR / group).glob("*.yaml")]
    for name in SCHEMAS[group]:
        assert any(f"/schema/{group}/{name}@_here_" in t for t in texts), (group, name)


def test_csv_source_needs_a_path():
    with pytest.raises(ConfigError, match="source.path"):
        comanip.compose(["source=csv"])


def test_top_level_id_and_seed(compose_cfg):
    cfg = compose_cfg(["id=4", "seed=3"])
    assert cfg.id == 4 and cfg.seed == 3


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("id=5", "id"),
        ("plant.G_min=-0.5", "plant.G_min"),
        ("plant.G_min=3.0", "plant.G_min"),
        ("plant.G_nom=2.68", "plant.G_min"),  # G_nom >= G_max breaks the ordering
        ("plant.K=-0.01", "plant.K"),
        ("reward.w=1.5", "reward.w"),
        ("agent=ddqn agent.gamma=1.0", "agent.gamma"),
        ("agent=ddqn agent.eps_end=0.5 agent.eps_init=0.2", "agent.eps_end"),
        ("agent=ddqn agent.batch_size=100000", "agent.batch_size"),
        ("agent=ddqn agent.precision=fp16", "agent.precision"),
        ("train.eval_every=-1", "train.eval_every"),
        ("eval.episodes=0", "eval.episodes"),
        ("eval.train_human=heldout", "eval.train_human"),
        ("eval.humans=[nobody]", "eval.humans"),
        ("reward.unparked_penalty=-1", "reward.unparked_penalty"),
        ("fidelity.adaptive_episodes=1", "fidelity.adaptive_episodes"),
        ("env.obs_ticks=50", "env.obs_ticks"),
        ("env.compile_ticks=0", "env.compile_ticks"),
        ("panel.force_limit=[80,60]", "panel.force_limit"),
        ("human=cvae human.rollout_subject_by=cell", "human.rollout_subject_by"),
        ("human=cvae human.subject_dim=0 human.identity_steps=5", "human.identity_steps"),
        ("human=cvae human.identity_steps=5 human.identity_candidates=3",
         "human.identity_candidates"),
        ("human=cvae human.identity_steps=5 human.identity_episodes=1", "human.identity_episodes"),
        ("human=cvae human.identity_adaptive=false", "human.identity_adaptive"),
        ("human=cvae human.identity_target=spread", "human.identity_target"),
        ("human=cvae human.identity_steps=5 human.identity_target=mean", "human.identity_target"),
        ("human=cvae human.identity_latent=true", "human.identity_latent"),
        ("human=cvae human.identity_parking=true", "human.identity_parking"),
        ("human=cvae human.identity_spread_weight=5", "human.identity_spread_weight"),
        ("human=cvae human.identity_steps=5 human.identity_spread_weight=-1",
         "human.identity_spread_weight"),
        ("human=cvae human.identity_common_noise=true", "human.identity_common_noise"),
        ("human=cvae human.identity_rounds=1", "human.identity_rounds"),
        ("human=cvae human.identity_steps=5 human.identity_round_steps=3",
         "human.identity_round_steps"),
        ("human=cvae human.identity_steps=5 human.identity_rounds=-1", "human.identity_rounds"),
        ("human=cvae human.identity_steps=5 human.identity_rounds=1 "
         "human.identity_round_epochs=0", "human.identity_round_epochs"),
        ("human=cvae human.identity_steps=5 human.identity_rounds=1 "
         "human.identity_round_episodes=1", "human.identity_round_episodes"),
        ("human=cvae human.identity_steps=5 human.identity_round_roughness_weight=0.3",
         "human.identity_round_roughness_weight"),
        ("human=cvae human.identity_steps=5 human.identity_rounds=1 "
         "human.identity_round_roughness_weight=-1", "human.identity_round_roughness_weight"),
        ("human=cvae human.identity_steps=5 human.identity_round_spread_weight=100",
         "human.identity_round_spread_weight"),
        ("human=cvae human.identity_steps=5 human.identity_rounds=1 "
         "human.identity_round_spread_weight=-1", "human.identity_round_spread_weight"),
        ("human=cvae human.restarts=1", "human.restarts"),
        ("human=cvae human.identity_steps=5 human.restarts=1", "human.restarts"),
        ("human=cvae_spread human.restarts=-1", "human.restarts"),
        ("human=cvae_spread human.restart_stride=3", "human.restart_stride"),
        ("human=cvae_spread human.restarts=1 human.restart_stride=0", "human.restart_stride"),
        ("human=cvae_spread human.restart_choice=floors", "human.restart_choice"),
        ("human=cvae_spread human.restarts=1 human.restart_choice=best", "human.restart_choice"),
    ],
)
def test_invalid_values_fail_with_key(override, key):
    with pytest.raises(ConfigError) as err:
        comanip.compose(override.split())
    assert err.value.key == key
    assert str(err.value).startswith(f"{key}:")


def test_unknown_agent_names_the_group():
    with pytest.raises(MissingConfigException) as err:
        comanip.compose(["agent=telepathy"])
    assert "agent/telepathy" in str(err.value)
    assert "fixed_nom" in str(err.value)  # lists what exists


def test_wrong_type_fails_at_composition_with_key():
    with pytest.raises(ConfigCompositionException) as err:
        comanip.compose(["plant.K=abc"])
    assert "plant.K" in str(err.value.__cause__) or "plant.K" in str(err.value)


def test_unknown_key_fails_at_composition():
    with pytest.raises(ConfigCompositionException):
        comanip.compose(["plant.mass_of_moon=1"])


def test_hydra_run_dirs_under_outputs(compose_cfg):
    cfg = compose_cfg([], return_hydra_config=True)
    assert cfg.hydra.run.dir.startswith("outputs/")
    assert cfg.hydra.sweep.dir.startswith("outputs/")
    assert "seed" in cfg.hydra.job.config.override_dirname.exclude_keys


def test_compose_is_plain_dictconfig():
    cfg = comanip.compose(["agent=fixed_min"])
    assert OmegaConf.select(cfg, "agent.gain") == "min"
    assert "hydra" not in cfg


def test_cache_is_per_user_unless_comanip_cache_is_set(monkeypatch, tmp_path):
    from comanip.config import user_cache_dir

    monkeypatch.delenv("COMANIP_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert user_cache_dir() == str(tmp_path / "xdg" / "comanip")
    monkeypatch.chdir(tmp_path)  # not relative to the working folder
    assert comanip.compose([]).paths.cache == str(tmp_path / "xdg" / "comanip")
    monkeypatch.setenv("COMANIP_CACHE", str(tmp_path / "mine"))
    assert comanip.compose([]).paths.cache == str(tmp_path / "mine")


def test_every_schema_module_is_loaded_before_composing():
    """A module that declares a schema (``@schema(...)``) is imported by components.load, so a
    new component is a file and a YAML, with no list to extend."""
    root = Path(comanip.__file__).parent
    declaring = []
    for f in root.rglob("*.py"):
        if "\n@schema(" in f.read_text():
            declaring.append(".".join(f.relative_to(root.parent).with_suffix("").parts))
    assert "comanip.humans.parametric" in declaring and "comanip.loggers" in declaring
    for name in declaring:
        assert name in sys.modules, f"{name} declares a schema but components.load misses it"


COMPONENT_OPTIONS = [(g, n) for g in COMPONENT_GROUPS for n in SCHEMAS.get(g, {})]


@pytest.mark.parametrize(("group", "name"), COMPONENT_OPTIONS)
def test_every_component_schema_builds(group, name):
    """Each option of a component group is a schema with a ``build`` method, no kind switch."""
    schema = SCHEMAS[group][name]
    assert callable(getattr(schema, "build", None)), (group, name)
