"""Cache keys come from the schemas: a new field is in every key unless it is marked."""

from __future__ import annotations

from dataclasses import field, make_dataclass

import pytest
from omegaconf import OmegaConf

import comanip
from comanip.artifacts import keys
from comanip.config import (
    KEY_UNLESS_DEFAULT,
    NOT_IN_KEY,
    SCHEMAS,
    USE_ONLY,
    derive,
    key_unless,
    use_unless,
)

SINGLE = ("pareto", "reward", "train", "fidelity", "data", "deploy")  # sections without options
SECTIONS = [(group, name) for group, options in SCHEMAS.items() for name in options]
SECTIONS += [(section, section) for section in SINGLE]


def _config_for(group: str, name: str):
    """A composed config whose ``group`` section is the option ``name``."""
    overrides = {("human", "cvae"): ["human=cvae"], ("human", "population"): ["human=population"],
                 ("agent", "fixed"): ["agent=fixed_nom"],
                 ("intent", "ann"): ["intent=ann"], ("logger", "wandb"): ["logger=wandb"],
                 ("logger", "none"): ["logger=none"],
                 ("logger", "tensorboard"): ["logger=tensorboard"],
                 ("agent", "ann"): ["agent=ann"], ("agent", "ddqn"): ["agent=ddqn"],
                 ("robot", "ur_rtde"): ["robot=ur_rtde", "robot.host=h"],
                 ("sensor", "netft"): ["sensor=netft", "sensor.host=h"],
                 ("source", "csv"): ["source=csv", "source.path=p"],
                 ("source", "store"): ["source=store"]}  # fmt: skip
    return comanip.compose(overrides.get((group, name), []))


def _with_extra_field(cfg, group, value, metadata):
    """``cfg`` with a new field ``extra`` in the section's schema, set to ``value``."""
    schema = keys.schema_of(cfg, group)
    extended = make_dataclass(f"{schema.__name__}Plus",
                              [("extra", int, field(default=0, metadata=metadata))],
                              bases=(schema,))  # fmt: skip
    node = OmegaConf.structured(extended)
    node.merge_with(OmegaConf.masked_copy(cfg[group], list(cfg[group].keys())))
    node.extra = value
    return derive(cfg, **{group: node})


@pytest.mark.parametrize(("group", "name"), SECTIONS, ids=[f"{g}-{n}" for g, n in SECTIONS])
def test_a_new_field_changes_the_key_unless_marked(group, name):
    cfg = _config_for(group, name)
    if group in SCHEMAS:
        assert keys.schema_of(cfg, group) is SCHEMAS[group][name]
    for metadata, levels, changes in [({}, keys.FIT, True), (USE_ONLY, keys.FIT, False),
                                      (USE_ONLY, keys.USE, True), (NOT_IN_KEY, keys.USE, False)]:
        a = _with_extra_field(cfg, group, 0, metadata)
        b = _with_extra_field(cfg, group, 1, metadata)
        ka, kb = keys.section_key(a, group, levels), keys.section_key(b, group, levels)
        assert (ka != kb) == changes, (group, name, metadata, levels)
    # added later with the old behaviour as its default: absent at it, in the key when set
    at_default = keys.section_key(_with_extra_field(cfg, group, 0, KEY_UNLESS_DEFAULT), group)
    assert "extra" not in at_default and at_default == keys.section_key(cfg, group)
    set_ = keys.section_key(_with_extra_field(cfg, group, 1, KEY_UNLESS_DEFAULT), group)
    assert set_ != at_default and set_["extra"] == 1
    # its default changed from 1 to 0: absent at the old value, in the key at the new default
    old = keys.section_key(_with_extra_field(cfg, group, 1, key_unless(1)), group)
    assert "extra" not in old and old == keys.section_key(cfg, group)
    assert keys.section_key(_with_extra_field(cfg, group, 0, key_unless(1)), group)["extra"] == 0
    # the same for a field of what is built with the section (the USE level only)
    use_old = _with_extra_field(cfg, group, 1, use_unless(1))
    assert keys.section_key(use_old, group, keys.USE) == keys.section_key(cfg, group, keys.USE)
    use_new = _with_extra_field(cfg, group, 0, use_unless(1))
    assert keys.section_key(use_new, group, keys.USE)["extra"] == 0
    assert "extra" not in keys.section_key(use_new, group)  # not the fitted model's


def test_the_artifact_keys_follow_their_sections(intent_checkpoint):
    from comanip.humans import cvae
    from comanip.intent import estimator as intent
    from comanip.stages import pareto

    base = comanip.compose(["human=cvae"])

    def same(fn, *overrides):
        return fn(base) == fn(comanip.compose(["human=cvae", *overrides]))

    assert not same(intent.fit_settings, "intent.l2=0.01")
    assert same(intent.fit_settings, "intent.checkpoint=/x.pt", "intent=ann")
    assert not same(intent.fit_settings, "split=subject")
    assert not same(cvae.fit_settings, "human.latent=4")
    assert same(cvae.fit_settings, "human.xi_0=0.5", "human.checkpoint=/x.pt")
    assert not same(pareto.settings, "pareto.n_quantiles=11")
    assert not same(pareto.settings, "env.jerk_cutoff=5")
    assert same(pareto.settings, "env.record=true")
    assert same(pareto.settings, "env.compile=true")  # how episodes are simulated, not fitted
