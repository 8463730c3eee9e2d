"""Progress shown to the user on stderr: a redrawn bar on a terminal, a line every 10 s in a log."""

from __future__ import annotations

import math
import sys
import time
from typing import TextIO


def format_hms(seconds: float) -> str:
    """``MM:SS`` (or ``H:MM:SS`` from one hour on); ``--:--`` when not finite."""
    if not math.isfinite(seconds):
        return "--:--"
    s = int(round(seconds))
    return f"{s // 3600:d}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60:02d}:{s % 60:02d}"


class Progress:
    """A plain-text progress bar on stderr: done/total, failures, throughput and ETA.

    On a terminal it redraws one line with ``\\r`` (at most 10 times a second); in a log file it
    prints a line at most every 10 s. ``ok_word`` (e.g. "achieved") shows the successes as
    ``achieved 3/4`` instead of counting errors; :meth:`set_total` moves the goalpost (a re-plan),
    so the ETA is always for the work still ahead.
    """

    def __init__(
        self,
        label: str,
        total: int,
        already: int = 0,
        stream: TextIO | None = None,
        enabled: bool = True,
        ok_word: str | None = None,
    ) -> None:
        self.label, self.total, self.already, self.ok_word = label, total, already, ok_word
        self.stream = stream if stream is not None else sys.stderr
        self._wanted = enabled
        self.enabled = enabled and total > 0
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.done = 0
        self.errors = 0
        self.t0 = time.monotonic()
        self._last = -1e9
        self._drawn = -1

    def update(self, ok: bool) -> None:
        self.done += 1
        self.errors += 0 if ok else 1
        self._draw(final=False)

    def set_total(self, total: int) -> None:
        """The total changed (at least what is done): redraw with the new ETA."""
        self.total = max(int(total), self.already + self.done)
        self.enabled = self._wanted and self.total > 0
        self._draw(final=False)

    def _draw(self, final: bool) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        n = self.already + self.done
        if final and self._drawn == n:
            if self.tty:
                print(file=self.stream, flush=True)
            return
        if not final and now - self._last < (0.1 if self.tty else 10.0) and n < self.total:
            return
        self._last = now
        self._drawn = n
        el = now - self.t0
        rate = self.done / el * 60.0 if el > 0 and self.done else float("nan")
        remaining = self.total - n
        eta = remaining / (rate / 60.0) if self.done and rate > 0 else float("nan")
        width = 24
        fill = int(width * n / self.total)
        bar = "#" * fill + "." * (width - fill)
        if self.ok_word is not None:
            err = f"  {self.ok_word} {self.done - self.errors}/{self.done}"
        else:
            err = f"  {self.errors} err" if self.errors else ""
        rate_txt = f"{rate:7.1f}/min" if math.isfinite(rate) else "    -/min"
        line = (
            f"{self.label} [{bar}] {n}/{self.total} {100 * n / self.total:3.0f}%{err}  {rate_txt}  "
            f"{format_hms(el)} elapsed  ETA {format_hms(eta) if remaining else '00:00'}"
        )
        if self.tty:
            print(f"\r{line}\x1b[K", end="\n" if final else "", file=self.stream, flush=True)
        else:
            print(line, file=self.stream, flush=True)

    def close(self) -> None:
        self._draw(final=True)
