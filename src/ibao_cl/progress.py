"""Progress of a long step, one class for every command: a tqdm bar on a terminal, a log line every tenth off one.

:class:`Progress` counts steps (``update``), takes a caller's ``(done, total)`` (``callback``, as
:func:`ibao_cl.reference.reference_ao` reports), and for frames (``unit="frame"``) also gives frames/s,
the ETA and the failures so far.  Off a terminal it prints one line to its stream (stderr) at each tenth
of the total, so that logs stay short.
"""

from __future__ import annotations

import sys
import time


class Progress:
    """Steps done of ``total``: a tqdm bar on a terminal, elsewhere a line on ``stream`` every tenth."""

    def __init__(self, desc: str, total: int | None = None, *, unit: str = "step", stream=None):
        self.desc, self.total, self.unit = desc, total, unit
        self.stream = stream if stream is not None else sys.stderr
        self.tty = getattr(self.stream, "isatty", lambda: False)()
        self.done = self.failed = 0
        self.logged, self.started, self.bar = -1, time.perf_counter(), None

    def start(self, total: int) -> None:
        """Begin counting ``total`` steps now (the rate and the ETA count from here)."""
        self.total, self.started = total, time.perf_counter()
        if self.tty and total:
            self._bar()

    def update(self, count: int = 1, *, failed: bool = False) -> None:
        """``count`` more steps done (``failed``: one of them failed)."""
        self.failed += int(failed)
        self.set(self.done + count)

    def callback(self, done: int, total: int) -> None:
        """As ``progress(done, total)`` for :func:`ibao_cl.reference.reference_ao`."""
        self.total = total
        self.set(done)

    def set(self, done: int) -> None:
        step, self.done = done - self.done, done
        if self.tty:
            bar = self._bar()
            bar.update(step)
            if self.failed:
                bar.set_postfix(failed=self.failed, refresh=False)
        elif self.total:
            tenth = min(10, 10 * done // self.total)
            if tenth > self.logged:
                self.logged = tenth
                print(self._line(), file=self.stream, flush=True)

    def _line(self) -> str:
        elapsed = time.perf_counter() - self.started
        share = f"{self.done}/{self.total}"
        percent = f"({100 * self.done // self.total} %)"
        if self.unit != "frame":
            return f"{self.desc}: {share} {percent}, {elapsed:.0f} s"
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        failed = f", {self.failed} failed" if self.failed else ""
        return f"{self.desc}: {share} frames {percent}, {rate:.2f} frames/s, ETA {eta:.0f} s{failed}"

    def _bar(self):
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=self.total, desc=self.desc, unit=self.unit, file=self.stream, leave=False,
                            smoothing=0.1)
        self.bar.total = self.total
        return self.bar

    def message(self, text: str) -> None:
        """A line about the run, above the bar on a terminal."""
        if self.bar is not None:
            self.bar.write(f"{self.desc}: {text}", file=self.stream)
        else:
            print(f"{self.desc}: {text}", file=self.stream, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def started(total: int, desc: str) -> Progress:
    """A :class:`Progress` of ``total`` steps, shown at once (at 0) so that a slow first step is visible."""
    progress = Progress(desc, total)
    progress.set(0)
    return progress
