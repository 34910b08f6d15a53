"""Progress that reaches every sink: a bar on a terminal, periodic log lines everywhere else.

On a terminal a long stage shows a tqdm bar. When stderr is not a terminal (a batch job, Slurm,
``nohup``, output redirected to a file), the bar becomes log lines through Python logging, so
Hydra's job log (``RUN/<command>.log``) holds them: one when the stage starts, one every
``COMANIP_PROGRESS_EVERY`` seconds (default 30) with done/total, rate and ETA, and one when it
ends. A caller that passes ``disable=True`` (a stage nested inside another) stays silent.
"""

from __future__ import annotations

import logging
import os
import sys
import time
from collections.abc import Iterable, Iterator
from typing import Any

from tqdm.auto import tqdm

log = logging.getLogger("comanip.progress")


def every() -> float:
    """Seconds between two progress lines when not on a terminal."""
    try:
        return max(0.0, float(os.environ.get("COMANIP_PROGRESS_EVERY", "30")))
    except ValueError:
        return 30.0


def duration(seconds: float) -> str:
    seconds = max(0.0, seconds)
    if seconds < 60:
        return f"{seconds:.0f} s"
    minutes, s = divmod(int(round(seconds)), 60)
    if minutes < 60:
        return f"{minutes} min {s} s"
    hours, minutes = divmod(minutes, 60)
    return f"{hours} h {minutes} min"


class Progress:
    """The subset of tqdm the stages use: iterate, ``update``, ``set_postfix``, ``close``, ``n``."""

    def __init__(self, iterable: Iterable | None = None, *, total: int | None = None,
                 desc: str = "", unit: str = "it", initial: int = 0, disable: bool | None = None,
                 leave: bool = False):  # fmt: skip
        if total is None and iterable is not None and hasattr(iterable, "__len__"):
            total = len(iterable)
        self.iterable, self.total, self.desc, self.unit = iterable, total, desc, unit
        self.n, self.postfix, self.closed = initial, "", False
        self.quiet = disable is True
        self.bar = None
        if not self.quiet and sys.stderr.isatty():
            self.bar = tqdm(total=total, desc=desc, unit=unit, initial=initial, leave=leave)
        self.start = self.last = time.perf_counter()
        self.first = initial
        if self.logs:
            what = f" ({total} {unit})" if total is not None else ""
            log.info("%s: started%s", desc, what)

    @property
    def logs(self) -> bool:
        return not self.quiet and self.bar is None

    def __iter__(self) -> Iterator:
        for item in self.iterable:
            yield item
            self.update(1)
        self.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def update(self, n: int = 1) -> None:
        self.n += n
        if self.bar is not None:
            self.bar.update(n)
        elif self.logs and time.perf_counter() - self.last >= every():
            self.last = time.perf_counter()
            log.info("%s", self.line())

    def set_postfix(self, **values: Any) -> None:
        self.postfix = ", ".join(f"{k}={v}" for k, v in values.items())
        if self.bar is not None:
            self.bar.set_postfix(**values)

    def line(self) -> str:
        """``desc: done/total (pct), rate, ETA, postfix``."""
        elapsed = time.perf_counter() - self.start
        rate = (self.n - self.first) / elapsed if elapsed > 0 else 0.0
        parts = [f"{self.n}/{self.total} {self.unit}" if self.total else f"{self.n} {self.unit}"]
        if self.total:
            parts[0] += f" ({100 * self.n / self.total:.0f} %)"
        parts.append(f"{rate:.3g} {self.unit}/s")
        if self.total and rate > 0:
            parts.append(f"ETA {duration((self.total - self.n) / rate)}")
        if self.postfix:
            parts.append(self.postfix)
        return f"{self.desc}: " + ", ".join(parts)

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self.bar is not None:
            self.bar.close()
        elif self.logs:
            elapsed = time.perf_counter() - self.start
            log.info("%s: done, %s in %s", self.desc, self.line().split(": ", 1)[1].split(",")[0],
                     duration(elapsed))  # fmt: skip
