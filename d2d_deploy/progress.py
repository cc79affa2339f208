"""Progress display: a tqdm bar on a terminal, plain lines in a log.

`progress_bar(...)` takes tqdm's arguments. When progress is wanted and stderr is a terminal
it returns a tqdm bar. Otherwise it returns a `PlainProgress` with the same few methods
(iterate, update, set_description, set_postfix, write, close, context manager) that writes no
carriage return: one line `desc: n/total unit, s` every LOG_INTERVAL_S seconds and one when
it closes (unless the last one said the same count), so that a log file or CI output reads line by line. With progress off it writes
nothing (`write` still prints: those are results, not progress).
"""
from __future__ import annotations

import sys
import time

from tqdm import tqdm

LOG_INTERVAL_S = 30.0  # s between two plain progress lines of one long job


def progress_bar(iterable=None, *, desc: str = "", total: int | None = None, unit: str = "it",
                 enabled: bool = True, **tqdm_kwargs):
    """A tqdm bar on a terminal (stderr is a tty), else a PlainProgress (silent if not `enabled`)."""
    if enabled and sys.stderr.isatty():
        return tqdm(iterable, desc=desc, total=total, unit=unit, file=sys.stderr, **tqdm_kwargs)
    return PlainProgress(iterable, desc=desc, total=total, unit=unit, silent=not enabled)


class PlainProgress:
    """tqdm's interface as used here, printed as whole lines to stderr (`fp`)."""

    def __init__(self, iterable=None, *, desc: str, total: int | None, unit: str, silent: bool):
        self.iterable, self.desc, self.unit, self.silent = iterable, desc, unit, silent
        self.total = total if total is not None else (len(iterable) if hasattr(iterable, "__len__") else None)
        self.n, self.postfix, self.fp = 0, "", sys.stderr
        self.start = self.last_line = time.monotonic()
        self.closed, self.printed_n = False, None

    def __iter__(self):
        for item in self.iterable:
            yield item
            self.update(1)
        self.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def update(self, n: int = 1) -> None:
        self.n += n
        now = time.monotonic()
        if now - self.last_line >= LOG_INTERVAL_S:
            self.last_line = now
            self._line()

    def set_description(self, desc: str, refresh: bool = True) -> None:
        self.desc = desc

    def set_postfix(self, refresh: bool = True, **values) -> None:
        self.postfix = ", ".join(f"{k} {v}" for k, v in values.items())

    def write(self, line: str, file=None) -> None:
        print(line, file=file or self.fp, flush=True)

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            if self.printed_n != self.n:  # the last interval line may already say it
                self._line()

    def _line(self) -> None:
        if self.silent:
            return
        self.printed_n = self.n
        count = f"{self.n}/{self.total}" if self.total is not None else str(self.n)
        extra = f", {self.postfix}" if self.postfix else ""
        print(f"{self.desc}: {count} {self.unit}, {time.monotonic() - self.start:.1f} s{extra}", file=self.fp, flush=True)
