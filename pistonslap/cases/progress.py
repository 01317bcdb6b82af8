"""A progress bar on stderr with rate (cases/h) and ETA; one line per update when not a TTY."""
from __future__ import annotations

import sys
import time


def _fmt_s(s: float) -> str:
    if s != s or s == float("inf"):
        return "?"
    s = int(round(s))
    h, r = divmod(s, 3600)
    m, sec = divmod(r, 60)
    return f"{h}h{m:02d}m" if h else f"{m}m{sec:02d}s" if m else f"{sec}s"


class Progress:
    """Count finished cases of ``total`` and show rate and ETA.

    On a terminal the bar is redrawn in place; otherwise (logs, pipes) one
    line is printed per finished case.
    """

    def __init__(self, total: int, label: str = "sweep", *, stream=None, enabled: bool = True,
                 note: str = "", width: int = 28):
        self.total, self.label, self.note, self.width = total, label, note, width
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = enabled and hasattr(self.stream, "isatty") and self.stream.isatty()
        self.done = self.failed = 0
        self.t0 = time.perf_counter()
        if enabled:
            self._draw(start=True)

    def line(self) -> str:
        n = self.done + self.failed
        el = time.perf_counter() - self.t0
        rate = n / el if el > 0 and n else 0.0
        eta = (self.total - n) / rate if rate else float("nan")
        frac = n / self.total if self.total else 1.0
        fill = int(round(frac * self.width))
        bar = "#" * fill + "." * (self.width - fill)
        extra = f", {self.failed} failed" if self.failed else ""
        note = f" ({self.note})" if self.note else ""
        return (f"{self.label}: [{bar}] {n}/{self.total} {100 * frac:3.0f}%{extra}, "
                f"{3600 * rate:.1f} cases/h, elapsed {_fmt_s(el)}, ETA {_fmt_s(eta) if n < self.total else '0s'}"
                f"{note}")

    def _draw(self, start: bool = False) -> None:
        if not self.enabled:
            return
        if self.tty:
            self.stream.write("\r" + self.line() + "\x1b[K")
        elif not start or self.total == 0:
            self.stream.write(self.line() + "\n")
        else:
            self.stream.write(f"{self.label}: {self.total} cases to run{' (' + self.note + ')' if self.note else ''}\n")
        self.stream.flush()

    def update(self, ok: bool = True) -> None:
        if ok:
            self.done += 1
        else:
            self.failed += 1
        self._draw()

    def close(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()
