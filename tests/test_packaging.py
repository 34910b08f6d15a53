"""A non-editable install (``pip install .``) carries the top-level ``conf/`` as
``comanip.conf``, composes, finds comanip's Hydra launcher and runs a command."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_non_editable_install_composes_and_runs(tmp_path):
    target = tmp_path / "site"
    build = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
         "--target", str(target), str(ROOT)],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert build.returncode == 0, build.stderr[-3000:]
    assert (target / "comanip" / "conf" / "config.yaml").is_file()
    env = dict(os.environ, PYTHONPATH=str(target))
    probe = ("import comanip; from hydra.core.plugins import Plugins; "
             "from hydra.plugins.launcher import Launcher; "
             "print(comanip.__file__); print(comanip.compose(['agent=ann']).agent.kind); "
             "print([p.__name__ for p in Plugins.instance().discover(Launcher)])")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    file, kind, launchers = out.stdout.strip().splitlines()[-3:]
    assert file.startswith(str(target)) and kind == "ann" and "ComanipLauncher" in launchers
    run = subprocess.run(
        [sys.executable, "-m", "comanip.evaluate", "agent=fixed_nom", "human=parametric", "id=4",
         "eval.episodes=4", "eval.traces=false", "reward.scalers=none",
         f"hydra.run.dir={tmp_path / 'run'}"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    assert (tmp_path / "run" / "metrics.json").is_file()
