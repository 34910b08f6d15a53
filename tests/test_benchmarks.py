"""The benchmark scripts stay in step with the package: each imports and has its ``main``."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

BENCHMARKS = sorted(p for p in (Path(__file__).parent.parent / "benchmarks").glob("*.py")
                    if not p.name.startswith("_"))  # _common.py: their shared helpers


@pytest.mark.parametrize("script", BENCHMARKS, ids=[p.stem for p in BENCHMARKS])
def test_a_benchmark_imports_and_has_its_main(script, monkeypatch):
    monkeypatch.syspath_prepend(str(script.parent))  # they import each other by name
    spec = importlib.util.spec_from_file_location(f"benchmark_{script.stem}", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert callable(getattr(module, "main", None)), script.name
