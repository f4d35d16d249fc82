"""Progress of a long command: done/total, rate and ETA.

On a terminal, a tqdm bar on stderr; anywhere else (a pipe, a log file, CI) a plain line
every `every` seconds and one at the end, so that a log shows the command is alive without
carriage returns. Commands finish with their own one-screen summary on stdout.

    with Progress(total=frames, unit="frames", label="fsds") as bar:
        bar.update(n)          # n more done (thread-safe)
"""

from __future__ import annotations

import sys
import threading
import time
from typing import IO, Any

from tqdm import tqdm


class Progress:
    def __init__(self, total: int | None, unit: str, label: str, *, every: float = 5.0,
                 file: IO[str] | None = None, enabled: bool = True) -> None:
        self.total, self.unit, self.label, self.every = total, unit, label, every
        self.file = file if file is not None else sys.stderr
        self.enabled = enabled
        self.n = 0
        self._lock = threading.Lock()
        self._begin = time.monotonic()
        self._last_line = self._begin
        isatty = getattr(self.file, "isatty", None)
        self._bar: tqdm | None = None
        if enabled and isatty is not None and isatty():
            self._bar = tqdm(total=total, unit=unit, desc=label, file=self.file, dynamic_ncols=True,
                             unit_scale=True, leave=True)

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def update(self, n: int = 1) -> None:
        with self._lock:
            self.n += n
            if self._bar is not None:
                self._bar.update(n)
            elif self.enabled and time.monotonic() - self._last_line >= self.every:
                self._line()

    def set(self, done: int) -> None:
        """Done so far (absolute), for a counter polled from elsewhere."""
        with self._lock:
            more = done - self.n
        if more > 0:
            self.update(more)

    def _line(self) -> None:
        now = time.monotonic()
        self._last_line = now
        elapsed = now - self._begin
        rate = self.n / elapsed if elapsed > 0 else 0.0
        text = f"{self.label}: {self.n:,}"
        if self.total:
            eta = (self.total - self.n) / rate if rate > 0 else 0.0
            text += f"/{self.total:,} {self.unit} ({100 * self.n / self.total:.0f} %)"
        else:
            text += f" {self.unit}"
        text += f", {rate:,.0f}/s, {tqdm.format_interval(elapsed)} elapsed"
        if self.total and self.n < self.total:
            text += f", ETA {tqdm.format_interval(eta)}"
        print(text, file=self.file, flush=True)

    def close(self) -> None:
        with self._lock:
            if self._bar is not None:
                self._bar.close()
                self._bar = None
            elif self.enabled and self.n:
                self._line()
            self.enabled = False
