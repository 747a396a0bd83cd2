"""Progress of the report's stages on the terminal.

On a terminal each stage gets a bar, redrawn in place, that fills in
proportion to the time the stage usually takes (the typical seconds for
the paper's arm below; it stops at 95 % until the stage ends) and then
shows the stage's measured time. Elsewhere (a pipe, a log file, CI), one
plain line per stage start and end.
"""

from __future__ import annotations

import threading
import time

__all__ = ["StageProgress", "QuietProgress"]

# Typical seconds of each stage for the paper's arm, for the bar only.
_TYPICAL = {"design": 1.0, "verify": 2.5, "closure": 0.1, "simulate": 1.0, "codegen": 6.0, "figures": 2.0,
            "write": 0.5}
_WIDTH = 28


class QuietProgress:
    """Reports nothing (the API's default)."""

    def start(self, name):
        pass

    def done(self, name, ok=True):
        pass


class StageProgress:
    """Stage progress on a stream: bars on a terminal, plain lines otherwise.

    Parameters
    ----------
    stream : file
        Usually ``sys.stderr``.
    tty : bool, optional
        Default ``stream.isatty()``.
    """

    def __init__(self, stream, tty=None):
        self.stream = stream
        self.tty = stream.isatty() if tty is None else tty
        self.t0 = 0.0
        self.name = None
        self.stop = threading.Event()
        self.thread = None

    def _bar(self, fraction, note):
        filled = int(round(_WIDTH * fraction))
        return f"\r  {self.name:<9} [{'#' * filled}{'.' * (_WIDTH - filled)}] {note}"

    def _tick(self):
        typical = _TYPICAL.get(self.name, 2.0)
        while not self.stop.wait(0.2):
            t = time.monotonic() - self.t0
            self.stream.write(self._bar(min(0.95, t / typical), f"{t:5.1f} s"))
            self.stream.flush()

    def start(self, name):
        """A stage begins."""
        self.name, self.t0 = name, time.monotonic()
        if not self.tty:
            print(f"dracon report: {name} ...", file=self.stream, flush=True)
            return
        self.stop.clear()
        self.thread = threading.Thread(target=self._tick, daemon=True)
        self.thread.start()

    def done(self, name, ok=True):
        """The stage ``name`` ended (``ok``: without an error)."""
        t = time.monotonic() - self.t0
        word = "done" if ok else "FAILED"
        if not self.tty:
            print(f"dracon report: {name} {word} ({t:.1f} s)", file=self.stream, flush=True)
            return
        self.stop.set()
        if self.thread is not None:
            self.thread.join()
        self.stream.write(self._bar(1.0 if ok else 0.0, f"{t:5.1f} s {word}") + "\n")
        self.stream.flush()
