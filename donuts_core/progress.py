"""Progress shown to the user on stderr: a redrawn bar on a terminal, a line every 10 s in a log;
a long step without a count of its own (:class:`Stage`) a line every few seconds."""

from __future__ import annotations

import math
import re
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


#: A :class:`Stage` shows itself once it has run this long (s), then every STAGE_EVERY_S.
STAGE_AFTER_S = 2.0
STAGE_EVERY_S = 3.0


class Stage:
    """A step that may take a while (a scenario's generation and validation, a planner run, a model
    compile), shown on stderr so that no command is silent for more than a few seconds.

    Used as ``with Stage("donuts plan", "planning with faf1"):``. A step that ends within
    ``after_s`` (default STAGE_AFTER_S) shows nothing. A longer one shows ``PROG: LABEL ...`` once
    ``after_s`` has passed, then the time so far every ``every_s`` (STAGE_EVERY_S), from a
    background thread, so that a step that cannot report its own progress (a compile, a validation
    loop) still shows that it runs. On a terminal that is one line redrawn and erased at the end; in
    a log, a line each time and, when the step succeeds, its duration.
    """

    def __init__(
        self,
        prog: str,
        label: str,
        stream: TextIO | None = None,
        after_s: float | None = None,
        every_s: float | None = None,
    ) -> None:
        import threading

        self.prog, self.label = prog, label
        self.stream = stream if stream is not None else sys.stderr
        self.after_s = STAGE_AFTER_S if after_s is None else after_s
        self.every_s = STAGE_EVERY_S if every_s is None else every_s
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.shown = 0
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._beat, name="donuts-stage", daemon=True)
        self.t0 = time.monotonic()

    def _say(self, text: str) -> None:
        with self._lock:
            if self.tty:
                print(f"\r{text}\x1b[K", end="", file=self.stream, flush=True)
            else:
                print(text, file=self.stream, flush=True)
            self.shown += 1

    def _beat(self) -> None:
        wait = self.after_s
        while not self._stop.wait(wait):
            elapsed = time.monotonic() - self.t0
            self._say(f"{self.prog}: {self.label} ..." + (f" {format_hms(elapsed)}" if self.shown else ""))
            wait = self.every_s

    def __enter__(self) -> Stage:
        return self.start()

    def __exit__(self, kind: object, exc: object, tb: object) -> None:
        self.stop(ok=kind is None)

    def start(self) -> Stage:
        self.t0 = time.monotonic()
        self._thread.start()
        return self

    def stop(self, ok: bool = True) -> None:
        """End the step (once; later calls do nothing): erase its line, or say how long it took."""
        if self._stop.is_set():
            return
        self._stop.set()
        if self._thread.ident is not None:  # started
            self._thread.join()
        if not self.shown:
            return
        with self._lock:
            if self.tty:  # erase the status line: what follows (a summary, an error) stands alone
                print("\r\x1b[K", end="", file=self.stream, flush=True)
            elif ok:
                elapsed = time.monotonic() - self.t0
                print(f"{self.prog}: {self.label}: done in {elapsed:.1f} s", file=self.stream, flush=True)


#: The lines a :class:`Stage` prints in a log (``donuts plan: planning ... 00:05``, ``...: done in
#: 7.2 s``, ``primitive gear: starting the trials ...``): on exit status 2 the error is the one other
#: line, the last.
STAGE_LINE = re.compile(r"^[\w .-]+: .+?( \.\.\.( \d+(:\d\d)+)?|: done in \d+\.\d s)$")
