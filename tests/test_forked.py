"""The tests' command runner (``forked``) gives each command what a subprocess would: its own
working directory, environment, argv, exit status and output."""

from __future__ import annotations

import forked


def test_a_forked_command_has_its_own_folder_environment_and_status(tmp_path):
    (tmp_path / "doc.json").write_text('{"b": 1, "a": [2]}')
    ok = forked.run(["json.tool", "--sort-keys", "doc.json"], cwd=tmp_path)
    assert ok.returncode == 0 and ok.stdout.splitlines()[1].strip() == '"a": [', ok.stderr
    missing = forked.run(["json.tool", "nowhere.json"], cwd=tmp_path)
    assert missing.returncode != 0 and "nowhere.json" in missing.stderr
    env = {"PATH": "/usr/bin:/bin", "COMANIP_PROBE": "seen"}
    probe = tmp_path / "probe.py"
    probe.write_text("import os, sys\nprint(os.environ.get('COMANIP_PROBE'), sys.argv[1:])\n"
                     "raise SystemExit(3)\n")  # fmt: skip
    out = forked.run(["probe", "x", "-m"], cwd=tmp_path, env=env)
    assert out.returncode == 3 and out.stdout.strip() == "seen ['x', '-m']", out.stderr


def test_a_forked_command_leaves_no_folder_behind_once_read(tmp_path):
    proc = forked.start(["json.tool", "nowhere.json"], cwd=tmp_path)
    first = proc.communicate(timeout=60)
    assert "nowhere.json" in first[1] and proc.communicate() == first  # read twice, same output
    if forked.forking():  # the zygote's per-command folder of output files is gone
        assert not proc.folder.exists()
