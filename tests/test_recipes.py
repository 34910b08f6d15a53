"""The recipes in docs/recipes/ (a TorchRL user's DQN, a Gymnasium + SB3 user's) run as written,
against the public API only, in short."""

from __future__ import annotations

import ast
import importlib.util
import tempfile
from pathlib import Path

import pytest

RECIPES = Path(__file__).resolve().parents[1] / "docs" / "recipes"
PUBLIC = {"comanip", "comanip.gym"}  # what a recipe may import of ours


def load(name: str):
    spec = importlib.util.spec_from_file_location(f"recipe_{name}", RECIPES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("name", ["torchrl_dqn", "sb3_dqn"])
def test_recipes_use_only_the_public_api(name):
    tree = ast.parse((RECIPES / f"{name}.py").read_text())
    ours = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names
            if a.name.startswith("comanip")}  # fmt: skip
    ours |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)
             and (n.module or "").startswith("comanip")}  # fmt: skip
    assert ours and ours <= PUBLIC, ours


def test_torchrl_recipe_trains(capsys, intent_checkpoint):
    out = load("torchrl_dqn").main(["--frames", "200", "--batch", "100", "--norm-steps", "20",
                                    "id=4", f"intent.checkpoint={intent_checkpoint}"])  # fmt: skip
    assert out["decisions"] == 200
    assert out["returns"] and all(r < 0 for r in out["returns"])  # costs: negative returns
    assert "decisions, mean return" in capsys.readouterr().out


def test_sb3_recipe_trains(intent_checkpoint, tmp_path, monkeypatch):
    pytest.importorskip("stable_baselines3")
    (tmp_path / "tmp").mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))  # where SB3 puts its logs
    out = load("sb3_dqn").main(["--steps", "100", "id=4", f"intent.checkpoint={intent_checkpoint}"])
    assert out["return"] < 0 and isinstance(out["parked"], bool)
    assert not list((tmp_path / "tmp").iterdir())  # the recipe leaves nothing behind
