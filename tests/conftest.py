"""Shared fixtures: compose the package's configs the way Hydra apps do, then clear Hydra."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from comanip import CONF_DIR, components

components.load()  # the schemas beside their classes, registered before any test composes

# artifacts the tests build on demand (the default trial store, the Pareto scalers) go into a
# cache of this test run, shared with the commands tests run in subprocesses, and never into
# the user's own cache (a test run's time and results must not depend on what is there)
# (pytest-xdist workers inherit the first process' choice, so they build each artifact once,
# under the resolver's lock, and share it)
OWN_CACHE = "COMANIP_TEST_RUN_CACHE" not in os.environ  # made here: removed at the end
if OWN_CACHE:  # (not setdefault: its argument, a new folder, would be made either way)
    os.environ["COMANIP_TEST_RUN_CACHE"] = tempfile.mkdtemp(prefix="comanip-test-cache-")
os.environ["COMANIP_CACHE"] = os.environ["COMANIP_TEST_RUN_CACHE"]


@pytest.fixture
def compose_cfg():
    """compose_cfg(["agent=fixed_max", ...]) -> DictConfig (with the hydra node when asked)."""

    def _compose(overrides=(), return_hydra_config=False):
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            return compose(
                config_name="config",
                overrides=list(overrides),
                return_hydra_config=return_hydra_config,
            )

    yield _compose
    GlobalHydra.instance().clear()


@pytest.fixture(scope="session")
def intent_checkpoint(tmp_path_factory):
    """An intent checkpoint of the Table 3.1 shape with untrained, seeded weights (for wiring
    tests): the same weights whichever test asks first, so a test that needs the gain to move
    sees the same estimator in every run and order."""
    import torch

    import comanip
    from comanip.artifacts.checkpoints import save_checkpoint
    from comanip.intent.estimator import IntentNet, fit_settings

    cfg = comanip.compose([])
    path = tmp_path_factory.mktemp("ckpt") / "intent.pt"
    with torch.random.fork_rng(devices=[]):  # (and the tests after it draw what they did)
        torch.manual_seed(0)
        net = IntentNet(cfg.intent.window, list(cfg.intent.hidden), cfg.intent.leaky_slope)
    save_checkpoint(path, "intent", net.state_dict(), {"config": fit_settings(cfg)})
    return path


@pytest.fixture(scope="session")
def person_checkpoint(tmp_path_factory):
    """``person_checkpoint(option)``: a C-VAE checkpoint of the shape of ``human=option`` with
    untrained, seeded weights (for wiring tests), made once per option."""
    import torch

    import comanip
    from comanip.artifacts.checkpoints import save_checkpoint
    from comanip.humans.cvae import build, fit_settings

    made: dict[str, Path] = {}

    def checkpoint(option: str = "cvae") -> Path:
        if option not in made:
            settings = fit_settings(comanip.compose([f"human={option}"]))
            path = tmp_path_factory.mktemp("ckpt") / "human.pt"
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(0)
                model = build(settings, n_subjects=6)
            save_checkpoint(path, "human", model.state_dict(),
                            {"config": settings, "subjects": list(range(6))})  # fmt: skip
            made[option] = path
        return made[option]

    return checkpoint


@pytest.fixture(scope="session")
def human_checkpoint(person_checkpoint):
    """A C-VAE checkpoint of the default shape with untrained weights (for wiring tests)."""
    return person_checkpoint()


def pytest_sessionfinish(session, exitstatus):
    import forked

    forked.close()
    if OWN_CACHE:  # ~80 MB a run; a cache given by COMANIP_TEST_RUN_CACHE is the caller's
        shutil.rmtree(os.environ["COMANIP_TEST_RUN_CACHE"], ignore_errors=True)
