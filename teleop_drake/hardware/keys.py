"""The e-stop key of a running ``hardware run`` (docs/hardware.md, "E-stop").

:class:`KeyWatch` reads single key presses from a terminal (cbreak mode, restored on exit) in a
daemon thread; the control loop checks :attr:`KeyWatch.pressed` every period and e-stops both
arms (ESTOP, then ENABLE(0) in the cleanup) when one of ``keys`` was pressed.  Started only when
stdin is a terminal; any file descriptor works (tests use a pipe).
"""

from __future__ import annotations

import os
import select
import sys
import threading

ESTOP_KEYS = " eq"


class KeyWatch:
    """Watch ``fd`` for one of ``keys`` (default space, e, q); ``pressed`` is the first one seen."""

    def __init__(self, fd: int | None = None, keys: str = ESTOP_KEYS):
        self.fd = sys.stdin.fileno() if fd is None else fd
        self.keys = keys
        self.pressed: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._saved = None

    @property
    def keys_label(self) -> str:
        """The keys in words (for the start-up line)."""
        return " / ".join("space" if k == " " else k for k in self.keys)

    def __enter__(self) -> "KeyWatch":
        if os.isatty(self.fd):
            import termios
            import tty

            try:
                self._saved = termios.tcgetattr(self.fd)
                tty.setcbreak(self.fd)
            except termios.error:
                self._saved = None
        self._thread = threading.Thread(target=self._watch, name="estop-keys", daemon=True)
        self._thread.start()
        return self

    def _watch(self) -> None:
        while not self._stop.is_set() and self.pressed is None:
            try:
                ready, _, _ = select.select([self.fd], [], [], 0.05)
                if not ready:
                    continue
                data = os.read(self.fd, 64)
            except (OSError, ValueError):
                return
            if not data:
                return
            for ch in data.decode(errors="ignore"):
                if ch in self.keys:
                    self.pressed = ch
                    return

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self._saved is not None:
            import termios

            termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
            self._saved = None
