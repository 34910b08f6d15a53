"""Artifacts are resolved once, at the top: constructors refuse ``auto``; ``prepare`` builds
what is missing, and two processes build a missing artifact once."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

import comanip
from comanip.artifacts.checkpoints import CheckpointError
from comanip.stages.collect import store_path
from comanip.stages.resolve import artifact_lock, prepare


@pytest.fixture
def empty_cache(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    monkeypatch.setenv("COMANIP_CACHE", str(cache))
    return cache


def test_constructors_refuse_auto_and_say_how(empty_cache):
    cfg = comanip.compose(["agent=ann"])
    with pytest.raises(CheckpointError) as err:
        comanip.make_env(cfg)
    message = str(err.value)
    assert message.startswith("intent.checkpoint=auto is not resolved")
    assert "comanip.prepare(cfg)" in message and "make_env(cfg, prepare=True)" in message
    assert not empty_cache.exists()  # nothing was fitted or collected on the way


@pytest.mark.parametrize(
    ("overrides", "key"),
    [(["reward.scalers=auto"], "reward.scalers"), (["human=cvae", "reward.scalers=none"],
                                                   "human.checkpoint"),
     (["agent=ddqn", "agent.checkpoint=auto", "reward.scalers=none"], "agent.checkpoint")],
)  # fmt: skip
def test_every_auto_is_refused_below_the_top(empty_cache, overrides, key):
    from comanip.agents.policies import make_policy

    cfg = comanip.compose(overrides)
    with pytest.raises(CheckpointError, match=f"^{key}=auto is not resolved"):
        make_policy(cfg) if key == "agent.checkpoint" else comanip.make_env(cfg)
    assert not empty_cache.exists()


def test_prepare_turns_auto_into_paths_and_reuses_them(empty_cache):
    said = []
    cfg = comanip.compose(["source.sessions=1", "id=4"])
    ready = prepare(cfg, say=said.append)
    assert ready.reward.scalers.startswith(str(empty_cache / "pareto"))
    assert ready.data.store == str(store_path(cfg))
    assert len(said) == 2 and "collecting" in said[0] and "Pareto" in said[1]
    again = []
    assert prepare(cfg, say=again.append).reward.scalers == ready.reward.scalers
    assert again == []  # cached: nothing built, nothing announced
    comanip.make_env(ready, batch_size=2).reset()  # what it resolved is what the env takes


def test_a_second_process_waits_for_the_first_and_reuses_its_work(empty_cache, tmp_path):
    cfg = comanip.compose(["source.sessions=1", "reward.scalers=none"])
    path = store_path(cfg)
    script = ("import comanip; from comanip.stages.resolve import resolve_store; "
              "c = comanip.compose(['source.sessions=1', 'reward.scalers=none']); "
              "print('store', resolve_store(c).path)")  # fmt: skip
    env = dict(os.environ, COMANIP_CACHE=str(empty_cache))
    with artifact_lock(path):  # this process is building the store
        proc = subprocess.Popen([sys.executable, "-u", "-c", script], env=env, text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
        deadline = time.time() + 120
        first = proc.stdout.readline()
        assert "another process is building" in first, first + proc.stderr.read()[-2000:]
        assert time.time() < deadline
        from comanip.stages.collect import build_store

        build_store(cfg, progress=False)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err[-3000:]
    assert "collecting" not in out  # it reused the store this process built
    assert f"store {path}" in out


@pytest.mark.parametrize("native", [True, False])
def test_auto_precision_is_this_machines_and_keys_the_agent_as_what_ran(empty_cache, monkeypatch,
                                                                          native):
    from comanip.agents import policies
    from comanip.stages.resolve import training_key

    monkeypatch.setattr(policies, "native_bf16", lambda device: native)
    base = ["agent=ddqn", "human=parametric", "reward.scalers=none", "intent=none"]
    auto = prepare(comanip.compose([*base, "agent.precision=auto"]), skip=("agent",))
    assert auto.agent.precision == ("bf16" if native else "fp32")
    ran = prepare(comanip.compose([*base, f"agent.precision={auto.agent.precision}"]),
                  skip=("agent",))  # fmt: skip
    other = prepare(comanip.compose([*base, "agent.precision=" + ("fp32" if native else "bf16")]),
                    skip=("agent",))  # fmt: skip
    # an AMX machine's auto agents are the bf16 agents cached before auto existed
    assert training_key(auto) == training_key(ran) != training_key(other)


def test_the_trainer_refuses_an_unresolved_precision(empty_cache):
    from comanip.config import ConfigError
    from comanip.stages.train import run

    cfg = comanip.compose(["agent=ddqn", "human=parametric", "agent.precision=auto"])
    with pytest.raises(ConfigError, match="agent.precision.*prepare"):
        run(cfg, empty_cache / "run")
    assert not empty_cache.exists()
