"""Run ``python -m comanip.<command> ...`` for the tests, in a fork of one warm interpreter.

A command spends 5-7 s importing torch, TorchRL, Hydra and the package before it does anything;
the tests run about 150 commands. ``run``/``start`` hand each to a *zygote*: one Python started
once per test session that has imported those libraries (nothing else: it never runs a torch
op, starts no thread and holds no config) and forks a child per command. The child is a
process of its own, as under ``subprocess``: its own working directory, environment, argv,
stdin from ``/dev/null``, stdout/stderr into files, exit status and signals; it runs the entry
module with ``runpy`` as ``python -m`` does (module as ``__main__``, argv[0] its file), then the
exit handlers, and leaves with ``os._exit``. The zygote reaps it and writes its exit status
(negative for a signal, as ``subprocess`` reports it).

What a fork cannot show (interpreter start-up, import-time output, the signal handlers of a
fresh process, an installed wheel) is shown by the tests that keep real subprocesses
(``test_interrupts``, ``test_packaging``, the override pre-check's no-torch test).
``COMANIP_TEST_FORK=0`` runs every command as a real subprocess instead.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

PRELOAD = (  # what every command imports; the entry modules themselves run fresh as __main__
    "torch", "numpy", "hydra", "omegaconf", "tensordict", "torchrl.collectors", "torchrl.envs",
    "torchrl.objectives", "matplotlib.pyplot", "comanip.components", "comanip.utils",
    "comanip.stages.resolve", "comanip.stages.train", "comanip.stages.fit_human",
    "comanip.stages.fit_intent", "comanip.stages.pareto", "comanip.stages.collect",
    "comanip.evaluation.comparison", "comanip.robot.runtime", "comanip.robot.loop",
)  # fmt: skip


def forking() -> bool:
    return os.environ.get("COMANIP_TEST_FORK", "1") != "0" and hasattr(os, "fork")


class Started:
    """A command started in the zygote: the part of ``subprocess.Popen`` the tests use."""

    def __init__(self, folder: Path, pid: int, merged: bool):
        self.folder, self.pid, self.merged = folder, pid, merged
        self.returncode: int | None = None
        self.output: tuple[str, str] | None = None

    def poll(self) -> int | None:
        rc = self.folder / "rc"
        if self.returncode is None and rc.exists():
            self.returncode = int(rc.read_text())
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() > deadline:
                os.kill(self.pid, signal.SIGKILL)
                raise subprocess.TimeoutExpired(f"pid {self.pid}", timeout)
            time.sleep(0.02)
        return self.returncode

    def communicate(self, timeout: float | None = None) -> tuple[str, str]:
        if self.output is None:  # read once, then drop the folder: 150 commands a session
            self.wait(timeout)
            out = (self.folder / "stdout").read_text(errors="replace")
            err = "" if self.merged else (self.folder / "stderr").read_text(errors="replace")
            shutil.rmtree(self.folder, ignore_errors=True)
            self.output = (out, err)
        return self.output


class Zygote:
    """The warm interpreter: one JSON request a line on its stdin, a pid a line back."""

    def __init__(self):
        self.proc = subprocess.Popen([sys.executable, __file__, "--serve"], text=True,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE)  # fmt: skip
        self.lock = threading.Lock()
        ready = self.proc.stdout.readline()
        if ready.strip() != "ready":
            raise RuntimeError(f"the test zygote did not start: {ready!r}")

    def start(self, module_args: list[str], cwd, env: dict, merge: bool) -> Started:
        folder = Path(tempfile.mkdtemp(prefix="comanip-cmd-"))
        request = {"argv": [str(a) for a in module_args], "cwd": str(cwd or os.getcwd()),
                   "env": dict(env), "folder": str(folder), "merge": merge}  # fmt: skip
        with self.lock:
            self.proc.stdin.write(json.dumps(request) + "\n")
            self.proc.stdin.flush()
            pid = int(self.proc.stdout.readline())
        return Started(folder, pid, merge)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.stdin.close()
            self.proc.wait(timeout=30)


_ZYGOTE: Zygote | None = None


def _zygote() -> Zygote:
    global _ZYGOTE
    if _ZYGOTE is None or _ZYGOTE.proc.poll() is not None:
        _ZYGOTE = Zygote()
    return _ZYGOTE


def start(module_args: list[str], *, cwd=None, env: dict | None = None, merge: bool = False):
    """Start ``python -m <module_args>``; ``merge``: stderr into stdout. Popen-like."""
    env = dict(os.environ if env is None else env)
    if not forking():
        return subprocess.Popen([sys.executable, "-m", *map(str, module_args)], cwd=cwd, env=env,
                                text=True, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT if merge else subprocess.PIPE)  # fmt: skip
    return _zygote().start(module_args, cwd, env, merge)


def run(module_args: list[str], *, cwd=None, env: dict | None = None,
        timeout: float = 600) -> subprocess.CompletedProcess:  # fmt: skip
    """``subprocess.run([python, -m, *module_args], capture_output=True, text=True)``."""
    proc = start(module_args, cwd=cwd, env=env)
    out, err = proc.communicate(timeout=timeout)
    return subprocess.CompletedProcess(module_args, proc.returncode, out, err)


def close() -> None:
    if _ZYGOTE is not None:
        _ZYGOTE.close()


# --------------------------------------------------------------------------- the zygote
def _child(request: dict) -> None:
    """In the fork: become ``python -m argv...`` in its own folder and environment."""
    import atexit
    import runpy
    import traceback

    folder = Path(request["folder"])
    os.dup2(os.open(os.devnull, os.O_RDONLY), 0)
    flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC
    os.dup2(os.open(folder / "stdout", flags), 1)
    os.dup2(1 if request["merge"] else os.open(folder / "stderr", flags), 2)
    os.chdir(request["cwd"])
    sys.path[0] = os.getcwd()  # as ``python -m`` puts it first
    os.environ.clear()
    os.environ.update(request["env"])
    module, *args = request["argv"]
    sys.argv = [module, *args]
    code = 0
    try:
        runpy.run_module(module, run_name="__main__", alter_sys=True)
    except SystemExit as stop:
        code = stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
        if not isinstance(stop.code, int | None):
            print(stop.code, file=sys.stderr)
    except BaseException:  # noqa: BLE001 (as the interpreter would: traceback, status 1)
        traceback.print_exc()
        code = 1
    try:
        atexit._run_exitfuncs()
    finally:
        for stream in (sys.stdout, sys.stderr):
            if not stream.closed:  # a command may close its own stdout (json.tool does)
                stream.flush()
        os._exit(code)


def _reap(children: dict[int, Path]) -> None:
    while children:
        try:
            pid, status = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return
        folder = children.pop(pid, None)
        if folder is not None:  # the status written whole, then renamed: never half-read
            tmp = folder / "rc.tmp"
            tmp.write_text(str(os.waitstatus_to_exitcode(status)))
            tmp.rename(folder / "rc")


def _serve() -> None:
    import importlib
    import selectors

    os.environ.setdefault("MPLBACKEND", "Agg")
    for name in PRELOAD:
        importlib.import_module(name)
    from comanip import components

    components.load()
    children: dict[int, Path] = {}
    sel = selectors.DefaultSelector()
    sel.register(sys.stdin, selectors.EVENT_READ)
    print("ready", flush=True)
    while True:
        if sel.select(timeout=0.02):
            line = sys.stdin.readline()
            if not line:
                break
            request = json.loads(line)
            sys.stdout.flush()
            sys.stderr.flush()
            pid = os.fork()
            if pid == 0:
                _child(request)
            children[pid] = Path(request["folder"])
            print(pid, flush=True)
        _reap(children)
    while children:  # stdin closed: wait for what still runs
        _reap(children)
        time.sleep(0.02)


if __name__ == "__main__" and sys.argv[1:] == ["--serve"]:
    _serve()
