"""Every command as a user runs it, against hostile paths and failing disks: refused in one line
with exit status 2, nothing outside the tool's own folders changed, no traceback.

Commands run as processes of their own, several at once: forks of the warm interpreter of
``forked`` (real subprocesses where a private mount namespace wraps them)."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import forked
import pytest

import comanip
from comanip.artifacts.store import DataError, TrialStore, write_store
from comanip.collect import run as collect

GOLDEN = Path(__file__).parent / "golden" / "guards"
COMMANDS = ("collect", "analyze", "fit_intent", "fit_human", "pareto", "train", "evaluate",
            "report", "deploy")  # fmt: skip


def snapshot(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` (names and contents)."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def user_folder(root: Path) -> Path:
    """A folder of someone's work, which no command may touch."""
    folder = root / "work"
    (folder / "thesis").mkdir(parents=True)
    (folder / "notes.txt").write_text("do not lose me\n")
    (folder / "thesis" / "chapter1.tex").write_text("\\chapter{One}\n")
    return folder


def launch(args: list[str], cwd: Path, env: dict | None = None, wrap: list[str] = ()):
    if not wrap:
        return forked.start(args, cwd=cwd, env=env)
    cmd = [*wrap, sys.executable, "-m", *args]
    return subprocess.Popen(cmd, cwd=cwd, env=env or dict(os.environ), text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip


def finish(procs: dict[str, subprocess.Popen], timeout: float = 600) -> dict[str, tuple]:
    out = {}
    for k, p in procs.items():  # communicate first: a full pipe would block the child
        stdout, stderr = p.communicate(timeout=timeout)
        out[k] = (p.returncode, stdout, stderr)
    return out


def one_line_exit_2(result, name: str) -> str:
    code, _, err = result
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert code == 2, f"{name}: exit {code}\n{err[-3000:]}"
    assert len(lines) == 1 and lines[0].startswith("error: "), f"{name}:\n{err[-3000:]}"
    assert "Traceback" not in err
    return lines[0]


# ------------------------------------------------------------------ destructive operations
@pytest.fixture(scope="module")
def store(tmp_path_factory) -> TrialStore:
    out = tmp_path_factory.mktemp("store") / "trials"
    return collect(comanip.compose([f"data.store={out}", "source.sessions=1"]))


REFUSED = {
    "export_working_dir": ["export=.", "data.overwrite=true"],
    "export_user_folder": ["export=work", "data.overwrite=true"],
    "export_user_folder_no_flag": ["export=work"],
    "export_user_file": ["export=work/notes.txt", "data.overwrite=true"],
    "export_parent_of_working_dir": ["export=..", "data.overwrite=true"],
}


def test_refused_replacements_change_nothing(store, tmp_path):
    cwd, runs = tmp_path / "cwd", tmp_path / "runs"
    work = user_folder(cwd)
    before = snapshot(cwd)
    cases = {case: ["source=store", f"data.store={store.path}", *extra]
             for case, extra in REFUSED.items()}  # fmt: skip
    cases["store_user_folder"] = ["source.sessions=1", f"data.store={work}", "data.overwrite=true"]
    cases["store_user_file"] = ["source.sessions=1", f"data.store={work / 'notes.txt'}",
                                "data.overwrite=true"]  # fmt: skip
    procs = {case: launch(["comanip.collect", *args, f"hydra.run.dir={runs / case}"], cwd=cwd)
             for case, args in cases.items()}  # fmt: skip
    for case, result in finish(procs).items():
        line = one_line_exit_2(result, case).replace(str(tmp_path), "<tmp>")
        assert "overwrite" not in line, line  # never a hint to force it
        assert line == (GOLDEN / f"{case}.txt").read_text().strip(), case
    assert snapshot(cwd) == before
    assert not list(cwd.glob(".*"))  # no temporary left behind either


@pytest.mark.parametrize("target", ["/", "~", "cwd"])
def test_root_home_and_working_dir_are_never_replaced(store, target, monkeypatch, tmp_path):
    def forbidden(*args, **kwargs):
        raise AssertionError("a protected folder was about to be removed or renamed")

    monkeypatch.setattr(shutil, "rmtree", forbidden)
    monkeypatch.setattr(os, "replace", forbidden)
    monkeypatch.chdir(tmp_path)
    path = {"/": Path("/"), "~": Path.home(), "cwd": Path.cwd()}[target]
    from comanip.artifacts.store import export_csv

    with pytest.raises(DataError, match="root, home or working folder"):
        export_csv(store, path, overwrite=True)
    with pytest.raises(DataError, match="root, home or working folder"):
        write_store(path, store.trials, [store.trial(0)], source="x", D=0.4, config_hash="x",
                    overwrite=True)  # fmt: skip


def test_own_store_and_export_are_replaced_with_the_flag(store, tmp_path):
    from comanip.artifacts.store import export_csv

    export_csv(store, tmp_path / "csv")
    with pytest.raises(DataError, match="pass data.overwrite=true"):
        export_csv(store, tmp_path / "csv")
    export_csv(store, tmp_path / "csv", overwrite=True)
    assert (tmp_path / "csv" / "manifest.json").is_file()
    assert [p.name for p in tmp_path.iterdir()] == ["csv"]


def test_dead_writers_store_temporary_is_swept(store, tmp_path):
    stale = tmp_path / ".trials.999999999.deadbeef.tmp"  # no such pid
    (stale / "ticks").mkdir(parents=True)
    (stale / "ticks" / "x.memmap").write_bytes(b"\0" * 1024)
    live = tmp_path / f".other.{os.getpid()}.cafe0000.tmp"
    live.mkdir()
    write_store(tmp_path / "trials", store.trials[:1], [store.trial(0)], source="x", D=0.4,
                config_hash="x")  # fmt: skip
    assert not stale.exists() and live.exists()


def test_full_disk_is_refused_before_memory_mapping(store, tmp_path, monkeypatch):
    usage = shutil.disk_usage(tmp_path)
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage._replace(free=100_000))
    with pytest.raises(DataError, match="not enough free space"):
        write_store(tmp_path / "s", store.trials[:1], [store.trial(0)], source="x", D=0.4,
                    config_hash="x")  # fmt: skip
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ a disk that refuses
def _private_mount(options: str, folder: Path) -> list[str] | None:
    """A command prefix that runs inside a private mount namespace where ``folder`` is a
    tmpfs mounted with ``options`` (root only); None where that is not possible."""
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        return None
    probe = subprocess.run(["unshare", "-m", "sh", "-c", f"mount -t tmpfs -o {options} tmpfs "
                            f"{folder}"], capture_output=True)  # fmt: skip
    if probe.returncode != 0:
        return None
    script = f'mount -t tmpfs -o {options} tmpfs "{folder}" && exec "$0" "$@"'
    return ["unshare", "-m", "sh", "-c", script]


def _every_command(extra: list[str], run_root: Path) -> dict[str, list[str]]:
    base = ["human=parametric", "id=4", "eval.episodes=4"]
    per = {
        "collect": [],
        "analyze": [],
        "fit_intent": [],
        "fit_human": [],
        "pareto": [],
        "train": ["agent=ddqn", "intent=none", "agent.episodes=8", "agent.envs=4",
                  "agent.warmup_frames=16", "agent.batch_size=8", "train.final_eval_episodes=4",
                  "train.eval_episodes=4"],
        "evaluate": ["agent=ann"],
        "report": [f"sweep_dir={run_root}"],
        "deploy": ["agent=ann", "deploy.duration=1"],
    }
    assert set(per) == set(COMMANDS)
    return {c: [f"comanip.{c}", *base, *args, *extra, f"hydra.run.dir={run_root / c}"]
            for c, args in per.items()}  # fmt: skip


# the commands a default run tries every failure on; the slow run tries the others too
FIRST = ("collect", "train", "evaluate")
SUBSETS = [pytest.param(FIRST, id="first"),
           pytest.param(tuple(c for c in COMMANDS if c not in FIRST), id="rest",
                        marks=pytest.mark.slow)]  # fmt: skip


@pytest.mark.parametrize("subset", SUBSETS)
def test_every_command_with_a_read_only_cache_is_one_line(tmp_path, subset):
    cache = tmp_path / "cache"
    cache.mkdir()
    wrap = _private_mount("ro", cache)
    if wrap is None:
        if os.geteuid() == 0:
            pytest.skip("needs a private mount namespace (unshare) to make a read-only folder")
        cache.chmod(0o555)
        wrap = []
    runs = tmp_path / "runs"
    runs.mkdir()
    env = dict(os.environ, COMANIP_CACHE=str(cache))
    procs = {c: launch(args, cwd=tmp_path, env=env, wrap=wrap)
             for c, args in _every_command([], runs).items()
             if c != "report" and c in subset}  # fmt: skip
    for name, result in finish(procs).items():
        line = one_line_exit_2(result, name)
        assert "Read-only file system" in line or "Permission denied" in line, (name, line)


def test_every_command_with_a_zero_length_checkpoint_is_one_line(tmp_path):
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    empty.with_suffix(".npz").write_bytes(b"")
    runs = tmp_path / "runs"
    runs.mkdir()
    # the commands that read a checkpoint (collect, analyze, the fits and pareto read none)
    given = {
        "train": ["intent=ann", f"intent.checkpoint={empty}"],
        "evaluate": ["human=cvae", f"human.checkpoint={empty}"],
        "deploy": [f"deploy.controller={empty.with_suffix('.npz')}"],
        "report": [],
    }
    cmds = _every_command([], runs)
    procs = {c: launch(cmds[c][:-1] + extra + cmds[c][-1:], cwd=tmp_path)
             for c, extra in given.items()}  # fmt: skip
    results = finish(procs)
    for name in ("train", "evaluate", "deploy"):
        line = one_line_exit_2(results[name], name)
        assert "cannot be read" in line or "not a readable" in line, line
    assert "no finished runs" in one_line_exit_2(results["report"], "report")
    resume = launch(cmds["train"][:-1] + [f"train.resume={empty}", cmds["train"][-1] + "-resume"],
                    cwd=tmp_path)  # fmt: skip
    assert "cannot be read" in one_line_exit_2(finish({"r": resume})["r"], "train.resume")


def test_a_full_disk_is_one_line_and_leaves_no_temporary(tmp_path):
    disk = tmp_path / "disk"
    disk.mkdir()
    wrap = _private_mount("size=256k", disk)
    if wrap is None:
        pytest.skip("needs a private mount namespace (unshare) for a small disk")
    proc = launch(["comanip.collect", "source.sessions=1", f"data.store={disk / 'store'}",
                   f"hydra.run.dir={tmp_path / 'run'}"], cwd=tmp_path, wrap=wrap)  # fmt: skip
    line = one_line_exit_2(finish({"collect": proc})["collect"], "collect")
    assert "not enough free space" in line


# ------------------------------------------------------------------ run dirs and sweeps
def test_runs_started_together_get_their_own_folders(tmp_path):
    args = ["comanip.evaluate", "agent=fixed_nom", "human=parametric", "id=4", "eval.episodes=4",
            "eval.traces=false", "reward.scalers=none"]  # fmt: skip
    results = finish({k: launch(args, cwd=tmp_path) for k in range(3)})
    assert all(code == 0 for code, _, _ in results.values()), results
    found = sorted(tmp_path.glob("outputs/evaluate/*/*/metrics.json"))
    assert len(found) == 3 and len({p.parent for p in found}) == 3


def test_a_sweep_goes_on_past_a_failed_job(tmp_path):
    sweep = tmp_path / "sweep"
    proc = launch(["comanip.evaluate", "-m", "agent=fixed_nom", "human=parametric", "id=4,5,6",
                   "eval.episodes=4", "eval.traces=false", "reward.scalers=none",
                   f"hydra.sweep.dir={sweep}"], cwd=tmp_path)  # fmt: skip
    code, _, err = finish({"sweep": proc})["sweep"]
    assert code == 1, err[-3000:]  # the number of failed jobs
    assert len(list(sweep.rglob("metrics.json"))) == 2  # id=4 and id=6 both ran
    assert "job #1 (agent=fixed_nom human=parametric id=5" in err
    assert "1 of 3 jobs failed" in err and "Traceback" not in err


def test_unique_dir_claims_the_next_free_name(tmp_path, monkeypatch):
    from comanip import config

    monkeypatch.setattr(config, "_UNIQUE", {})
    base = str(tmp_path / "run")
    (tmp_path / "run").mkdir()
    (tmp_path / "run-2").mkdir()
    assert config.unique_dir(base) == base + "-3"
    assert config.unique_dir(base) == base + "-3"  # the same answer within a process


@pytest.mark.parametrize(("override", "line"), [
    ("agnet=ddqn", "error: agnet: no such key or config group; did you mean agent?"),
    ("agent=dqn", "error: agent: no option 'dqn' (did you mean ddqn?); the options: ann, ddqn, "
                  "fixed_max, fixed_min, fixed_nom"),
])  # fmt: skip
def test_a_misspelt_override_is_one_line_before_the_heavy_imports(override, line):
    from comanip.config import check_overrides

    check_overrides(["hydra/launcher=joblib", "hydra.run.dir=x", "-m", "agent=ann,ddqn",
                     "+extra=1", "agent=choice(ann,ddqn)", "experiment=smoke", "plant.K=2"])
    """No hint to append a key with ``+``; torch is not even imported yet."""
    probe = ("import runpy, sys\n"
             f"sys.argv = ['comanip.train', {override!r}]\n"
             "try:\n    runpy.run_module('comanip.train', run_name='__main__')\n"
             "except SystemExit as stop:\n"
             "    print('torch' in sys.modules, stop.code)\n")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert out.stdout.split() == ["False", "2"], out.stderr[-2000:]
    assert out.stderr.strip().splitlines() == [line]
