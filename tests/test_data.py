"""The protocol, the trial store, CSV import (good and bad input) and export round trips."""

from __future__ import annotations

import collections
import hashlib
from pathlib import Path

import forked
import numpy as np
import pandas as pd
import pytest

import comanip
from comanip.artifacts.store import (
    TICK_KEYS,
    DataError,
    TrialStore,
    export_csv,
)
from comanip.collect import run as collect
from comanip.stages.collect import config_hash, protocol, store_path

GOLDEN = Path(__file__).parent / "golden" / "import"


def folder_hash(path: Path) -> str:
    h = hashlib.sha256()
    for f in sorted(p for p in path.rglob("*") if p.is_file()):
        h.update(str(f.relative_to(path)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def default_store(tmp_path_factory) -> TrialStore:
    out = tmp_path_factory.mktemp("store") / "trials"
    return collect(comanip.compose([f"data.store={out}"]))


def small(tmp_path: Path, name: str, *overrides: str) -> TrialStore:
    cfg = comanip.compose([f"data.store={tmp_path / name}", "source.sessions=1", *overrides])
    return collect(cfg)


# ------------------------------------------------------------------ protocol and store
def test_protocol_structure():
    trials = protocol(comanip.compose([]))
    assert len(trials) == 720
    count = collections.Counter
    assert set(count(t["subject"] for t in trials).values()) == {120}
    assert set(count(t["condition"] for t in trials).values()) == {240}
    assert set(count(t["id"] for t in trials).values()) == {360}
    by_subject = collections.defaultdict(list)
    for t in trials:
        by_subject[t["subject"]].append((t["session"], t["condition"], t["id"]))
    orders = list(by_subject.values())
    assert all(o == orders[0] for o in orders)  # the same order for every subject
    sessions = collections.Counter(s for s, _, _ in orders[0])
    assert len(sessions) == 10 and set(sessions.values()) == {12}
    first = [(c, i) for s, c, i in orders[0] if s == 0]
    assert set(count(first).values()) == {2}  # 3 gains x 2 IDs x 2 reps per session
    assert [c for s, c, _ in orders[0] if s == 0] != [c for s, c, _ in orders[0] if s == 1]


def test_twelve_subjects_run_the_same_protocol_on_other_people():
    """panel=twelve_subjects: each of twelve subjects the thesis' 120 trials in the same order,
    and their parameters another draw than the six's (another store, another cache key)."""
    from comanip.humans.parametric import Panel
    from comanip.stages.collect import config_hash

    six, twelve = comanip.compose([]), comanip.compose(["panel=twelve_subjects"])
    trials = protocol(twelve)
    assert len(trials) == 1440
    assert set(collections.Counter(t["subject"] for t in trials).values()) == {120}
    assert [t for t in trials if t["subject"] == 0] == protocol(six)[:120]
    assert Panel(twelve.panel).table.shape == (12, len(Panel(six.panel).names))
    assert config_hash(twelve) != config_hash(six)


def test_default_collect_yields_the_thesis_protocol(default_store):
    s = default_store
    assert len(s) == 720
    assert collections.Counter(t["subject"] for t in s.trials) == {k: 120 for k in range(6)}
    assert collections.Counter(t["condition"] for t in s.trials) == {
        "min": 240,
        "nom": 240,
        "max": 240,
    }
    assert collections.Counter(t["id"] for t in s.trials) == {4: 360, 6: 360}
    assert s.manifest["source"] == "synthetic" and s.manifest["dt"] == pytest.approx(0.008)
    a = s.trial(0)
    assert set(a) == set(TICK_KEYS)
    assert len(a["t"]) == s.trials[0]["length"]
    assert np.allclose(np.diff(a["t"]), 0.008, atol=1e-6)


def test_same_seed_byte_identical_and_panel_seed_changes_it(tmp_path):
    a = small(tmp_path, "a")
    b = small(tmp_path, "b")
    c = small(tmp_path, "c", "panel.seed=7")
    assert folder_hash(a.path) == folder_hash(b.path)
    assert folder_hash(a.path) != folder_hash(c.path)
    assert a.data_hash == b.data_hash != c.data_hash


def test_auto_store_lives_in_the_cache_keyed_by_config(tmp_path):
    cfg = comanip.compose([f"paths.cache={tmp_path}", "source.sessions=1"])
    other = comanip.compose([f"paths.cache={tmp_path}", "source.sessions=1", "panel.seed=3"])
    assert store_path(cfg) != store_path(other)
    assert store_path(cfg).parent == tmp_path / "stores"
    collect(cfg)
    before = store_path(cfg).stat().st_mtime_ns
    collect(cfg)  # reused, not rebuilt
    assert store_path(cfg).stat().st_mtime_ns == before


def test_injected_faults_do_not_reach_the_store(tmp_path):
    """The protocol records clean sensors: a robustness run (``faults=moderate``) on an empty
    cache builds the clean store under the clean key, not a faulty one in its place."""
    clean = collect(comanip.compose([f"paths.cache={tmp_path / 'a'}", "source.sessions=1"]))
    faulty = collect(comanip.compose([f"paths.cache={tmp_path / 'b'}", "source.sessions=1",
                                      "faults=moderate"]))  # fmt: skip
    assert faulty.path.name == clean.path.name and faulty.data_hash == clean.data_hash


def test_a_shield_other_than_the_default_keys_its_own_store():
    """The shield shapes what the protocol records (it stops a robot that moves too fast); at
    its defaults the key is the one stores were cached under."""
    base = config_hash(comanip.compose([]))
    assert base == config_hash(comanip.compose(["safety.v_limit=1.0"]))  # the default
    assert base != config_hash(comanip.compose(["safety.v_limit=0.3"]))


def test_explicit_store_is_not_overwritten(tmp_path):
    small(tmp_path, "s")
    with pytest.raises(DataError, match="holds a trial store already; pass data.overwrite=true"):
        small(tmp_path, "s")
    small(tmp_path, "s", "data.overwrite=true")


def test_interrupted_collect_leaves_no_store(tmp_path, monkeypatch):
    import comanip.artifacts.store as data

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(data.TensorDict, "memmap_", boom)
    with pytest.raises(KeyboardInterrupt):
        small(tmp_path, "s")
    assert list(tmp_path.iterdir()) == []  # neither the store nor a temporary folder


def test_missing_store_path_is_a_clear_error(tmp_path):
    with pytest.raises(DataError, match="no trial store"):
        TrialStore.load(tmp_path / "nope")


def test_stored_data_shows_the_thesis_trends(default_store, tmp_path):
    from comanip.analyze import run as analyze

    cfg = comanip.compose([f"data.store={default_store.path}"])
    result = analyze(cfg, tmp_path)
    for name, by in result["trends"].items():
        assert all(by.values()), (name, by)
    for cond, fit in result["fitts"].items():
        assert fit["b"] > 0, cond
    for fig in result["figures"].values():
        assert (tmp_path / fig).stat().st_size > 10_000
    text = (tmp_path / "summary.md").read_text()
    assert "Fitts" in text and "fig4_1_profiles.png" in text
    assert (tmp_path / "analysis.json").is_file()


# ------------------------------------------------------------------ CSV import and export
def write_recorded(folder: Path, n: int = 4, *, with_F_r: bool = True) -> None:
    """Recorded trials as another tool writes them: pandas, columns in its own order."""
    folder.mkdir(parents=True, exist_ok=True)
    rows = []
    rng = np.random.default_rng(0)
    for i in range(n):
        k = 200 + 10 * i
        t = np.arange(k) / 125.0
        v = 0.3 * np.sin(np.pi * t / t[-1]) ** 2
        df = pd.DataFrame(
            {"G_H": np.ones(k), "t": t, "x": np.cumsum(v) / 125.0, "v": v,
             "F_h": 20 * np.sin(np.pi * t / t[-1]) + rng.normal(0, 0.1, k)}
        )  # fmt: skip
        if with_F_r:
            df["F_r"] = -df["F_h"] * 0.5
        df.to_csv(folder / f"trial{i}.csv", index=False)
        rows.append({"file": f"trial{i}.csv", "subject": i % 2, "id": 4 if i < 2 else 6,
                     "condition": ["min", "nom", "max", "adaptive"][i]})  # fmt: skip
    pd.DataFrame(rows).to_csv(folder / "manifest.csv", index=False)


def import_cfg(src: Path, out: Path, *extra: str):
    return comanip.compose(["source=csv", f"source.path={src}", f"data.store={out}", *extra])


def test_import_pandas_written_trials_and_analyze(tmp_path):
    write_recorded(tmp_path / "rec", with_F_r=False)
    store = collect(import_cfg(tmp_path / "rec", tmp_path / "store"))
    assert len(store) == 4
    assert store.manifest["source"].startswith("csv:")
    assert all(t["F_r_missing"] for t in store.trials)
    assert np.isnan(store.trial(0)["F_r"]).all()
    assert [t["condition"] for t in store.trials] == ["min", "nom", "max", "adaptive"]
    from comanip.analyze import run as analyze

    result = analyze(comanip.compose([f"data.store={store.path}"]), tmp_path / "analysis")
    assert {(m["condition"], m["id"]) for m in result["means"]} == {
        ("min", 4),
        ("nom", 4),
        ("max", 6),
        ("adaptive", 6),
    }


def test_import_spreadsheet_style_csv(tmp_path):
    """A spreadsheet export: BOM, CRLF, quoted cells, scientific notation, blank last line."""
    src = tmp_path / "rec"
    src.mkdir()
    lines = ["t,x,v,F_h,F_r,G_H"]
    for k in range(150):
        lines.append(f'"{k / 125.0:.6E}",{k * 1e-4},1.0E-2,"5.5",-2,1')
    (src / "a.csv").write_bytes(("\ufeff" + "\r\n".join(lines) + "\r\n\r\n").encode())
    (src / "manifest.csv").write_bytes(
        b"\xef\xbb\xbffile,subject,id,condition,session,rep\r\na.csv,3,6,nom,1,4\r\n"
    )
    store = collect(import_cfg(src, tmp_path / "store"))
    assert store.trials[0]["subject_label"] == "3" and store.trials[0]["session"] == 1
    assert store.trials[0]["subject"] == 0  # the index among the store's subjects
    assert store.trial(0)["F_h"][5] == pytest.approx(5.5)


def test_export_import_round_trip(tmp_path):
    original = small(tmp_path, "orig")
    export_csv(original, tmp_path / "csv")
    back = collect(import_cfg(tmp_path / "csv", tmp_path / "back"))
    assert len(back) == len(original)
    fields = ("subject", "id", "condition", "session", "rep", "length")
    for a, b in zip(original.trials, back.trials, strict=True):
        assert {k: a[k] for k in fields} == {k: b[k] for k in fields}
    for i in range(len(original)):
        for key in TICK_KEYS:
            np.testing.assert_array_equal(original.trial(i)[key], back.trial(i)[key])


def test_export_through_the_command(tmp_path):
    small(tmp_path, "orig")
    cfg = comanip.compose(
        ["source=store", f"data.store={tmp_path / 'orig'}", f"export={tmp_path / 'out'}"]
    )
    collect(cfg)
    assert (tmp_path / "out" / "manifest.csv").is_file()
    assert len(list((tmp_path / "out").glob("trial_*.csv"))) == 72


# ------------------------------------------------------------------ bad input, golden messages
def _good(folder: Path) -> None:
    write_recorded(folder, n=2)


def _edit_trial(folder: Path, fn) -> None:
    df = pd.read_csv(folder / "trial1.csv")
    fn(df).to_csv(folder / "trial1.csv", index=False)


def _edit_manifest(folder: Path, fn) -> None:
    df = pd.read_csv(folder / "manifest.csv")
    fn(df).to_csv(folder / "manifest.csv", index=False)


def _set(df, row, col, value):
    df = df.astype({col: object})
    df.loc[row, col] = value
    return df


BAD_CASES = {
    "missing_column": lambda f: _edit_trial(f, lambda d: d.drop(columns=["v"])),
    "unknown_column": lambda f: _edit_trial(f, lambda d: d.assign(torque=0.0)),
    "index_column": lambda f: pd.read_csv(f / "trial1.csv").to_csv(f / "trial1.csv"),
    "non_numeric": lambda f: _edit_trial(f, lambda d: _set(d, 7, "F_h", "12,5 N")),
    "nan": lambda f: _edit_trial(f, lambda d: _set(d, 3, "x", float("nan"))),
    "nan_text": lambda f: _set(pd.read_csv(f / "trial1.csv"), 3, "x", float("nan")).to_csv(
        f / "trial1.csv", index=False, na_rep="NaN"
    ),
    "inf": lambda f: _edit_trial(f, lambda d: _set(d, 4, "v", float("inf"))),
    "time_not_increasing": lambda f: _edit_trial(f, lambda d: _set(d, 10, "t", 0.0)),
    "bad_interval": lambda f: _edit_trial(f, lambda d: d.assign(t=d["t"] * 1.1)),
    "missing_file": lambda f: (f / "trial1.csv").unlink(),
    "id_out_of_range": lambda f: _edit_manifest(f, lambda d: _set(d, 1, "id", 5)),
    "condition_out_of_range": lambda f: _edit_manifest(
        f, lambda d: _set(d, 0, "condition", "huge")
    ),
    "missing_manifest": lambda f: (f / "manifest.csv").unlink(),
    "manifest_missing_column": lambda f: _edit_manifest(f, lambda d: d.drop(columns=["condition"])),
    # values checked as stored (float32)
    "overflow_float32": lambda f: _edit_trial(f, lambda d: _set(d, 6, "F_h", 1e39)),
    "epoch_time": lambda f: _edit_trial(f, lambda d: d.assign(t=1.7e9 + d["t"])),
    # paths confined to the folder, messages never echo more than an excerpt
    "absolute_path": lambda f: _edit_manifest(
        f, lambda d: _set(d, 0, "file", "/proc/self/environ")
    ),
    "outside_path": lambda f: _edit_manifest(f, lambda d: _set(d, 0, "file", "../../etc/passwd")),
    "symlink_out": lambda f: (
        (f / "link.csv").symlink_to("/etc/hostname"),
        _edit_manifest(f, lambda d: _set(d, 0, "file", "link.csv")),
    ),
    "long_cell": lambda f: _edit_trial(f, lambda d: _set(d, 2, "v", "SECRET" * 40)),
    # files a spreadsheet or another OS writes
    "utf16": lambda f: (f / "trial1.csv").write_bytes(
        (f / "trial1.csv").read_text().encode("utf-16")
    ),
    "latin1": lambda f: (f / "trial1.csv").write_bytes(
        (f / "trial1.csv").read_bytes().replace(b"G_H", b"G_H\xe9", 1)
    ),
    "huge_field": lambda f: (f / "trial1.csv").write_text("t,x\n" + "1" * 200_000 + ",2\n"),
    "empty_subject": lambda f: _edit_manifest(f, lambda d: _set(d, 0, "subject", "")),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_input_golden_message_and_nothing_written(tmp_path, case):
    src, out = tmp_path / "rec", tmp_path / "store"
    _good(src)
    BAD_CASES[case](src)
    with pytest.raises(DataError) as err:
        collect(import_cfg(src, out))
    golden = GOLDEN / f"{case}.txt"
    assert str(err.value).strip() == golden.read_text().strip()
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["rec"]  # no temporary folder either


def test_bad_input_exits_nonzero_from_the_command_line(tmp_path):
    src, out = tmp_path / "rec", tmp_path / "store"
    _good(src)
    BAD_CASES["nan"](src)
    res = forked.run(["comanip.collect", "source=csv", f"source.path={src}", f"data.store={out}",
                      f"hydra.run.dir={tmp_path / 'run'}"], timeout=120)  # fmt: skip
    assert res.returncode == 2
    assert "trial1.csv, row 5, column x: missing value (empty cell)" in res.stderr
    assert not out.exists()


def test_string_subject_labels_are_kept_with_an_index(tmp_path):
    src = tmp_path / "rec"
    write_recorded(src, n=4)
    _edit_manifest(src, lambda d: d.assign(subject=["S10", "s2", "P3", "S10"]))
    store = collect(import_cfg(src, tmp_path / "store"))
    assert [t["subject_label"] for t in store.trials] == ["S10", "s2", "P3", "S10"]
    # natural order of the labels: P3, s2, S10
    assert [t["subject"] for t in store.trials] == [2, 1, 0, 2]
    from comanip.stages.fit_intent import split_trials

    cfg = comanip.compose([f"data.store={store.path}", "split=subject",
                           "split.holdout_subject=S10"])  # fmt: skip
    train, test = split_trials(store, cfg.split, seed=0)
    assert sorted(test) == [0, 3] and sorted(train) == [1, 2]
    export_csv(store, tmp_path / "csv")
    back = collect(import_cfg(tmp_path / "csv", tmp_path / "back"))
    assert [t["subject_label"] for t in back.trials] == ["S10", "s2", "P3", "S10"]
