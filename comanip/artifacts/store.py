"""Trial data: the thesis protocol on the synthetic panel, the trial store, CSV import and export.

A **trial store** is a folder:

    manifest.json   format, dt, units, source, D, config hash, data hash, flags
    trials.csv      one row per trial: trial, subject, id, condition, session, rep, length,
                    offset, F_r_missing, file
    ticks/          a tensordict memory-mapped store: the per-tick arrays t, x, v, F_h, F_r, G_H
                    of all trials end to end (trial i is rows offset[i] : offset[i] + length[i])

It loads lazily (memory maps) and is written atomically: everything goes into a hidden
temporary folder beside the target, which is renamed into place only when complete.

**Recorded trials** (``source=csv``): a folder with ``manifest.csv`` (columns
``file,subject,id,condition`` and optionally ``session,rep``) and one CSV per trial with the
header ``t,x,v,F_h,F_r,G_H`` (SI units; ``F_r`` may be left out). Every problem is reported
with the file, the row and the column, and nothing is written.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import re
import shutil
import uuid
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from comanip.config import ALL_CONDITIONS, FITTS_IDS, PlantConfig
from comanip.errors import UserError
from comanip.progress import Progress
from comanip.utils import excerpt, sweep_stale_temporaries

FORMAT = "comanip-trials/1"
TICK_KEYS = ("t", "x", "v", "F_h", "F_r", "G_H")
UNITS = {"t": "s", "x": "m", "v": "m/s", "F_h": "N", "F_r": "N", "G_H": "1"}
TRIAL_COLUMNS = (
    "trial", "subject", "subject_label", "id", "condition", "session", "rep", "length", "offset",
    "F_r_missing", "file",
)  # fmt: skip
EXPORT_FORMAT = "comanip-export/1"  # manifest.json of a CSV export: what may be replaced
CSV_CONDITIONS = ALL_CONDITIONS
DT = PlantConfig.dt  # the store format's sample interval: 125 Hz, the thesis' rate
DT_TOLERANCE = 0.05


class DataError(UserError):
    """Bad trial data or a bad store path; the message says where (file, row, column)."""


# --------------------------------------------------------------------------- the store
@dataclass
class TrialStore:
    """A loaded store: the manifest, the per-trial table and lazily mapped tick arrays."""

    path: Path
    manifest: dict
    trials: list[dict]
    ticks: TensorDict

    @classmethod
    def load(cls, path: str | Path) -> TrialStore:
        path = Path(path)
        if not path.exists():
            raise DataError(f"data.store: no trial store at {path}")
        meta = path / "manifest.json"
        if not meta.is_file() or not (path / "ticks").is_dir():
            raise DataError(f"data.store: {path} is not a trial store (no manifest.json/ticks)")
        manifest = json.loads(meta.read_text())
        if manifest.get("format") != FORMAT:
            raise DataError(
                f"data.store: {path} has format {manifest.get('format')!r}, need {FORMAT}"
            )
        with (path / "trials.csv").open(newline="") as f:
            trials = [_typed_trial(row) for row in csv.DictReader(f)]
        ticks = TensorDict.load_memmap(path / "ticks")
        return cls(path, manifest, trials, ticks)

    def __len__(self) -> int:
        return len(self.trials)

    def trial(self, i: int) -> dict[str, np.ndarray]:
        """Per-tick arrays of trial i (NumPy views of the memory map)."""
        row = self.trials[i]
        sl = slice(row["offset"], row["offset"] + row["length"])
        return {k: self.ticks[k][sl].numpy() for k in TICK_KEYS}

    def select(self, **where) -> list[int]:
        """Indices of trials whose manifest fields equal the given values."""
        return [i for i, r in enumerate(self.trials) if all(r[k] == v for k, v in where.items())]

    @property
    def data_hash(self) -> str:
        return self.manifest["data_hash"]

    @property
    def synthetic(self) -> bool:
        """Collected from the synthetic panel (so its people can be simulated again), not
        imported from recorded trials."""
        return str(self.manifest.get("source", "")).startswith("synthetic")


def _typed_trial(row: dict) -> dict:
    out = dict(row)
    for key in ("trial", "subject", "id", "session", "rep", "length", "offset"):
        out[key] = int(row[key])
    out["F_r_missing"] = row["F_r_missing"] in ("1", "True", "true")
    out["subject_label"] = row.get("subject_label") or str(out["subject"])
    return out


def write_store(
    path: str | Path,
    trials: list[dict],
    arrays: list[dict[str, np.ndarray]],
    *,
    source: str,
    D: float,
    config_hash: str,
    overwrite: bool = False,
) -> Path:
    """Write a store atomically. ``trials[i]`` describes ``arrays[i]`` (keys TICK_KEYS).

    Only a store this tool made may be replaced (and only with ``overwrite``)."""
    path = Path(path)
    check_replaceable(path, FORMAT, "data.store", "trial store", overwrite)
    if not trials:
        raise DataError("no trials to write")
    path.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale_temporaries(path.parent)
    n_ticks = sum(len(a["t"]) for a in arrays)
    check_free_space(path.parent, n_ticks * len(TICK_KEYS) * 4 + 64 * len(trials), "data.store")
    tmp = temporary_path(path)
    try:
        _write_into(tmp, trials, arrays, source=source, D=D, config_hash=config_hash)
        _swap_into_place(tmp, path)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return path


def check_replaceable(path: Path, fmt: str, key: str, what: str, overwrite: bool) -> None:
    """Refuse to write over anything but an empty folder or a ``what`` of format ``fmt`` that
    this tool made (its own ``manifest.json``); never the root, the home or the working
    folder or a parent of it."""
    resolved = path.resolve()
    cwd = Path.cwd().resolve()
    if resolved in {Path("/").resolve(), Path.home().resolve(), cwd, *cwd.parents}:
        raise DataError(f"{key}: {path} is the root, home or working folder (or holds it); "
                        f"a {what} needs a folder of its own")  # fmt: skip
    if not path.exists() and not path.is_symlink():
        return
    if path.is_symlink() or not path.is_dir():
        raise DataError(f"{key}: {path} exists and is not a folder; choose a new path")
    if not any(path.iterdir()):
        return
    if _manifest_format(path) != fmt:
        raise DataError(f"{key}: {path} exists and is not a {what} made by comanip; nothing "
                        "was changed; choose a new or empty folder")  # fmt: skip
    if not overwrite:
        raise DataError(f"{key}: {path} holds a {what} already; pass data.overwrite=true to "
                        "replace it")  # fmt: skip


def _manifest_format(folder: Path) -> str | None:
    try:
        meta = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return meta.get("format") if isinstance(meta, dict) else None


def check_free_space(folder: Path, needed: int, key: str) -> None:
    """Memory-mapped writes on a full disk end in SIGBUS, not an error: check first."""
    free = shutil.disk_usage(folder).free
    margin = 1 << 20
    if free < needed + margin:
        mb = (needed + margin) / 1e6
        raise DataError(f"{key}: not enough free space in {folder}: the store needs "
                        f"{mb:.1f} MB, {free / 1e6:.1f} MB are free")  # fmt: skip


def temporary_path(path: Path) -> Path:
    """A hidden sibling named after this process, so that a later writer can tell a dead
    writer's leftovers (:func:`comanip.utils.sweep_stale_temporaries`)."""
    return path.parent / f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp"


def _write_into(tmp: Path, trials, arrays, *, source, D, config_hash) -> None:
    tmp.mkdir(parents=True)
    lengths = [len(a["t"]) for a in arrays]
    offsets = np.concatenate(([0], np.cumsum(lengths)[:-1])).astype(int)
    flat = {
        k: torch.from_numpy(np.concatenate([a[k] for a in arrays]).astype(np.float32))
        for k in TICK_KEYS
    }
    ticks = TensorDict(flat, batch_size=[int(sum(lengths))])
    ticks.memmap_(tmp / "ticks")
    rows = []
    for i, (t, n, off) in enumerate(zip(trials, lengths, offsets, strict=True)):
        row = {k: t.get(k, "") for k in TRIAL_COLUMNS}
        row.update(trial=i, length=int(n), offset=int(off))
        row["F_r_missing"] = int(bool(t.get("F_r_missing", False)))
        rows.append(row)
    with (tmp / "trials.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=TRIAL_COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    data_hash = _hash_arrays(flat, rows)
    manifest = {
        "format": FORMAT,
        "source": source,
        "dt": DT,
        "D": D,
        "units": UNITS,
        "n_trials": len(rows),
        "n_ticks": int(sum(lengths)),
        "config_hash": config_hash,
        "data_hash": data_hash,
        "flags": {"F_r_missing_trials": int(sum(r["F_r_missing"] for r in rows))},
    }
    (tmp / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")


def _hash_arrays(flat: dict[str, torch.Tensor], rows: list[dict]) -> str:
    h = hashlib.sha256()
    for k in TICK_KEYS:
        h.update(k.encode())
        h.update(flat[k].numpy().tobytes())
    h.update(json.dumps(rows, sort_keys=True, default=str).encode())
    return h.hexdigest()[:16]


def _swap_into_place(tmp: Path, path: Path) -> None:
    if not path.exists():
        os.replace(tmp, path)
        return
    old = temporary_path(path)
    os.replace(path, old)
    try:
        os.replace(tmp, path)
    except BaseException:
        os.replace(old, path)
        raise
    shutil.rmtree(old, ignore_errors=True)


# --------------------------------------------------------------------------- CSV import
MANIFEST_REQUIRED = ("file", "subject", "id", "condition")
MANIFEST_OPTIONAL = ("session", "rep")
LABEL_MAX = 64  # characters of a subject label
EPOCH_LIKE = 1e5  # s: a first time stamp this large is absolute (e.g. Unix) time


class _Errors:
    def __init__(self, limit: int = 50):
        self.items: list[str] = []
        self.limit = limit

    def add(self, where: str, row: int | None, column: str | None, message: str) -> None:
        """One problem; names from the files (``where``, ``column``) are shown as short,
        sanitized excerpts, never whole."""
        loc = (
            _name(where)
            + (f", row {row}" if row is not None else "")
            + (f", column {_name(column)}" if column else "")
        )
        self.items.append(f"{loc}: {message}")

    def raise_if_any(self) -> None:
        if self.items:
            shown = self.items[: self.limit]
            more = len(self.items) - len(shown)
            tail = f"\n... and {more} more" if more else ""
            raise DataError(
                f"{len(self.items)} problem(s) in the recorded trials; nothing was written:\n"
                + "\n".join(shown)
                + tail
            )


def _name(text: str) -> str:
    return excerpt(text, quote=False)


def _read_csv(path: Path, name: str, errors: _Errors) -> tuple[list[str], list[list[str]]] | None:
    """Header and rows of a CSV, or None (with the problem added to ``errors``)."""
    try:
        with path.open(newline="", encoding="utf-8-sig") as f:  # tolerate a spreadsheet's BOM
            rows = [r for r in csv.reader(f) if any(cell.strip() for cell in r)]
    except UnicodeDecodeError as err:
        errors.add(name, None, None, f"not UTF-8 text (byte {err.start}); save it as UTF-8 CSV")
        return None
    except csv.Error as err:
        errors.add(name, None, None, f"not a CSV this tool can read ({_name(str(err))})")
        return None
    except OSError as err:
        errors.add(name, None, None, f"cannot be read ({err.strerror})")
        return None
    if not rows:
        return [], []
    return [h.strip() for h in rows[0]], rows[1:]


def _inside(folder: Path, entry: str, allow_outside: bool) -> str | None:
    """Why the manifest's ``entry`` may not be read, or None (absolute paths and anything
    that resolves outside ``folder``, symlinks followed, are refused unless allowed)."""
    target = Path(entry)
    if allow_outside:
        return None
    if target.is_absolute():
        return ("absolute paths are refused (the files must lie in the folder; "
                "source.allow_outside=true reads others)")
    try:
        (folder / target).resolve().relative_to(folder.resolve())
    except ValueError:
        return "resolves outside the folder (source.allow_outside=true reads it anyway)"
    return None


def read_manifest(folder: Path, errors: _Errors, allow_outside: bool = False) -> list[dict]:
    path = folder / "manifest.csv"
    if not path.is_file():
        errors.add("manifest.csv", None, None, "missing (the folder needs a manifest.csv)")
        return []
    table = _read_csv(path, "manifest.csv", errors)
    if table is None:
        return []
    header, rows = table
    for col in MANIFEST_REQUIRED:
        if col not in header:
            errors.add("manifest.csv", 1, col, "missing column")
    for col in header:
        if col not in MANIFEST_REQUIRED + MANIFEST_OPTIONAL:
            errors.add("manifest.csv", 1, col or "(empty)", _unknown_column_hint(col))
    if errors.items:
        return []
    out = []
    for r, cells in enumerate(rows, start=2):
        if len(cells) != len(header):
            errors.add("manifest.csv", r, None, f"{len(cells)} cells, header has {len(header)}")
            continue
        rec = dict(zip(header, (c.strip() for c in cells), strict=True))
        entry = {"file": rec["file"], "row": r}
        entry["subject_label"] = _label_cell(rec["subject"], r, errors)
        fid = _int_cell(rec["id"], "manifest.csv", r, "id", errors)
        if fid is not None and fid not in FITTS_IDS:
            errors.add("manifest.csv", r, "id", f"must be 4 or 6, got {fid}")
        entry["id"] = fid
        if rec["condition"] not in CSV_CONDITIONS:
            errors.add(
                "manifest.csv", r, "condition",
                f"must be one of {', '.join(CSV_CONDITIONS)}, got {excerpt(rec['condition'])}",
            )  # fmt: skip
        entry["condition"] = rec["condition"]
        for opt in MANIFEST_OPTIONAL:
            value = rec.get(opt, "")
            entry[opt] = _int_cell(value, "manifest.csv", r, opt, errors, low=0) if value else -1
        why = _inside(folder, rec["file"], allow_outside) if rec["file"] else "empty file name"
        if why:
            errors.add("manifest.csv", r, "file", f"{excerpt(rec['file'])}: {why}")
        elif not (folder / rec["file"]).is_file():
            errors.add("manifest.csv", r, "file", f"file {excerpt(rec['file'])} not found")
        out.append(entry)
    _index_subjects(out)
    return out


def _label_cell(value: str, row: int, errors: _Errors) -> str | None:
    """A subject label as recorded (``S01``, ``s2``, ``P3``, ``4``): any short printable text."""
    if not value:
        errors.add("manifest.csv", row, "subject", "empty subject label")
        return None
    if len(value) > LABEL_MAX or not value.isprintable():
        message = f"a label of at most {LABEL_MAX} printable characters, got {excerpt(value)}"
        errors.add("manifest.csv", row, "subject", message)
        return None
    return value


def _natural(label: str) -> list:
    """Sort key that puts S2 before S10."""
    return [int(p) if p.isdigit() else p.lower() for p in re.split(r"(\d+)", label)]


def _index_subjects(entries: list[dict]) -> None:
    """Each subject label gets an index (labels in natural order), the store keeps both."""
    labels = sorted({e["subject_label"] for e in entries if e["subject_label"]}, key=_natural)
    index = {label: k for k, label in enumerate(labels)}
    for e in entries:
        e["subject"] = index.get(e["subject_label"])


def _unknown_column_hint(col: str) -> str:
    hint = "unknown column"
    if col in ("", "Unnamed: 0", "index"):
        hint += " (an index column? write the CSV with index=False)"
    return hint


def _int_cell(value: str, where: str, row: int, col: str, errors: _Errors, low: int | None = None):
    try:
        number = float(value)
        if not number.is_integer():
            raise ValueError
        number = int(number)
    except (ValueError, OverflowError):
        errors.add(where, row, col, f"not an integer: {excerpt(value)}")
        return None
    if low is not None and number < low:
        errors.add(where, row, col, f"must be >= {low}, got {number}")
        return None
    return number


def read_trial(path: Path, name: str, errors: _Errors) -> tuple[dict[str, np.ndarray] | None, bool]:
    """One trial CSV -> arrays in the store's dtype (float32), checked as stored, and whether
    F_r was missing."""
    table = _read_csv(path, name, errors)
    if table is None:
        return None, False
    header, rows = table
    before = len(errors.items)
    required = [k for k in TICK_KEYS if k != "F_r"]
    for col in required:
        if col not in header:
            errors.add(name, 1, col, "missing column")
    for col in header:
        if col not in TICK_KEYS:
            errors.add(name, 1, col or "(empty)", _unknown_column_hint(col))
    if len(set(header)) != len(header):
        errors.add(name, 1, None, "duplicate column names")
    if len(errors.items) > before:
        return None, False
    if not rows:
        errors.add(name, None, None, "no samples")
        return None, False
    data = _parse_cells(rows, header, name, errors)
    if len(errors.items) > before:
        return None, False
    arrays = {col: data[:, c] for c, col in enumerate(header)}
    _check_time(arrays["t"], name, errors)
    if len(errors.items) > before:
        return None, False
    missing = "F_r" not in arrays
    if missing:
        arrays["F_r"] = np.full(len(rows), np.nan, dtype=np.float32)
    return arrays, missing


def _parse_cells(rows: list[list[str]], header: list[str], name: str,
                 errors: _Errors) -> np.ndarray:  # fmt: skip
    """The cells as float32 (the store's dtype); a value that is not finite once stored (an
    overflow to inf) is refused like a NaN."""
    data = np.full((len(rows), len(header)), np.nan, dtype=np.float32)
    for r, cells in enumerate(rows, start=2):
        if len(cells) != len(header):
            errors.add(name, r, None, f"{len(cells)} cells, header has {len(header)}")
            continue
        for c, cell in enumerate(cells):
            if not cell.strip():
                errors.add(name, r, header[c], "missing value (empty cell)")
                continue
            try:
                value = float(cell)
            except ValueError:
                errors.add(name, r, header[c], f"not a number: {excerpt(cell)}")
                continue
            if not math.isfinite(value):
                errors.add(name, r, header[c], f"not finite: {excerpt(cell.strip())}")
                continue
            with np.errstate(over="ignore"):
                stored = np.float32(value)
            if not np.isfinite(stored):
                errors.add(name, r, header[c], f"{excerpt(cell.strip())} overflows the store's "
                           "float32 (|x| > 3.4e38); rescale the column")  # fmt: skip
            data[r - 2, c] = stored
    return data


def _check_time(t: np.ndarray, name: str, errors: _Errors) -> None:
    """Time stamps as stored (float32): strictly increasing at 125 Hz."""
    epoch = f" (t starts at {float(t[0]):.6g} s: absolute time? shift it to start at 0, t - t[0])"
    hint = epoch if abs(float(t[0])) > EPOCH_LIKE else ""
    dt = np.diff(t.astype(np.float64))
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        r = int(bad[0]) + 3  # header is row 1, the first sample row 2; dt[i] ends at sample i+1
        a, b = float(t[bad[0]]), float(t[bad[0] + 1])
        errors.add(name, r, "t", f"time not strictly increasing ({a:.6g} s, then {b:.6g} s){hint}")
        return
    off = np.flatnonzero(np.abs(dt - DT) > DT_TOLERANCE * DT)
    if off.size:
        r = int(off[0]) + 3
        errors.add(
            name, r, "t",
            f"sample interval {dt[off[0]]:.6g} s is off 1/125 s by more than 5 %; resample the "
            "trial to 125 Hz first (e.g. linear interpolation onto t = k / 125)" + hint,
        )  # fmt: skip


def import_csv(folder: str | Path, progress: bool = True,
               allow_outside: bool = False) -> tuple[list[dict], list[dict]]:  # fmt: skip
    """Read and validate a folder of recorded trials; raises :class:`DataError` listing all
    problems (file, row, column) before anything is written."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(f"source.path: {folder} is not a folder")
    errors = _Errors()
    entries = read_manifest(folder, errors, allow_outside)
    errors.raise_if_any()
    trials, arrays = [], []
    for e in Progress(
        entries,
        desc="import",
        disable=None if progress and len(entries) >= 50 else True,
        leave=False,
    ):
        a, missing = read_trial(folder / e["file"], e["file"], errors)
        if a is None:
            continue
        trials.append(
            {
                "subject": e["subject"], "subject_label": e["subject_label"], "id": e["id"],
                "condition": e["condition"], "session": e["session"], "rep": e["rep"],
                "F_r_missing": missing, "file": e["file"],
            }
        )  # fmt: skip
        arrays.append({k: a[k].astype(np.float32) for k in TICK_KEYS})
    errors.raise_if_any()
    return trials, arrays


# --------------------------------------------------------------------------- CSV export
def export_csv(store: TrialStore, folder: str | Path, overwrite: bool = False) -> Path:
    """Write a store back to the import layout (atomically, like a store). Only an export this
    tool made may be replaced."""
    folder = Path(folder)
    check_replaceable(folder, EXPORT_FORMAT, "export", "CSV export", overwrite)
    folder.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale_temporaries(folder.parent)
    tmp = temporary_path(folder)
    try:
        tmp.mkdir()
        manifest = []
        for i, row in enumerate(store.trials):
            name = f"trial_{i:04d}.csv"
            a = store.trial(i)
            cols = [k for k in TICK_KEYS if not (k == "F_r" and row["F_r_missing"])]
            _write_trial_csv(tmp / name, cols, [a[k] for k in cols])
            manifest.append(
                {
                    "file": name, "subject": row["subject_label"], "id": row["id"],
                    "condition": row["condition"],
                    # -1: not recorded on import; written back as an empty cell
                    "session": row["session"] if row["session"] >= 0 else "",
                    "rep": row["rep"] if row["rep"] >= 0 else "",
                }
            )  # fmt: skip
        with (tmp / "manifest.csv").open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(manifest[0]), lineterminator="\n")
            w.writeheader()
            w.writerows(manifest)
        meta = {"format": EXPORT_FORMAT, "store": str(store.path), "data_hash": store.data_hash,
                "n_trials": len(manifest)}  # fmt: skip
        (tmp / "manifest.json").write_text(json.dumps(meta, indent=2) + "\n")
        _swap_into_place(tmp, folder)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return folder


def _write_trial_csv(path: Path, cols: list[str], arrays: Iterable[np.ndarray]) -> None:
    # float32 values printed with 9 significant digits read back bit for bit
    table = np.column_stack([np.asarray(a, dtype=np.float32) for a in arrays])
    with path.open("w", newline="") as f:
        f.write(",".join(cols) + "\n")
        for row in table:
            f.write(",".join(f"{v:.9g}" for v in row) + "\n")
