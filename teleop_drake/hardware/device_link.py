"""The device end of an emulated arm's serial link (Section 4.2's rig without the USB cable).

* :class:`PtyEnd` (default): a pseudo-terminal; the host opens its slave path, as it would
  ``/dev/ttyACM0``.  Bytes written to one side of a pty reach the other through the kernel's tty
  input worker, a thread at normal priority: on a loaded machine both directions can be late by
  tens of milliseconds whatever the priority of the two ends (docs/hardware.md, "Load").
* :class:`TcpEnd`: a TCP socket on 127.0.0.1; the host opens ``socket://127.0.0.1:PORT``
  (pyserial's socket URL).  Loopback delivery runs in the writer's own context, so a link between
  two real-time processes stays real-time.  One host at a time; a second connection is closed at
  once (like a busy port); when the host disconnects, the next one can connect.

Both: ``path`` (what the host opens), ``read()`` (every byte waiting, never blocks, ``b""`` when
none), ``write(frame)`` (non-blocking; False when the frame could not be sent whole: nobody
reading, a full buffer), ``close()``.
"""

from __future__ import annotations

import os
import socket
import termios
import tty

from .fdio import read_waiting

LINKS = ("pty", "tcp")


class PtyEnd:
    """A raw (no echo, no line editing) pseudo-terminal; the host opens ``path`` (the slave)."""

    def __init__(self):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave, termios.TCSANOW)
        attrs = termios.tcgetattr(self.slave)
        attrs[3] &= ~termios.ECHO
        termios.tcsetattr(self.slave, termios.TCSANOW, attrs)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)

    def read(self) -> bytes:
        """Bytes the host wrote (FIONREAD first: never waits on the tty input worker)."""
        try:
            return read_waiting(self.master)
        except OSError:
            return b""          # EIO: no process has the slave open

    def write(self, frame: bytes) -> bool:
        """Send ``frame``; False if it did not fit (nobody reading: like a full USB CDC buffer)."""
        try:
            return os.write(self.master, frame) == len(frame)
        except BlockingIOError:
            return False
        except OSError:
            return True         # no reader at all: the bytes go nowhere, as on an unplugged cable

    def close(self) -> None:
        """Close both sides."""
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


class TcpEnd:
    """A listening TCP socket on ``host`` (an ephemeral port unless ``port``); one host at a time."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0):
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind((host, port))
        self.listener.listen(2)
        self.listener.setblocking(False)
        self.client: socket.socket | None = None
        self.connections = 0
        self.path = f"socket://{host}:{self.listener.getsockname()[1]}"

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self.listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if self.client is not None:      # busy: one host at a time
                conn.close()
                continue
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.client = conn
            self.connections += 1

    def _drop(self) -> None:
        if self.client is not None:
            try:
                self.client.close()
            finally:
                self.client = None

    def read(self) -> bytes:
        """Bytes the host sent since the last call (accepts a waiting host first)."""
        self._accept()
        chunks = []
        while self.client is not None:
            try:
                chunk = self.client.recv(4096)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self._drop()
                break
            if not chunk:               # the host disconnected
                self._drop()
                break
            chunks.append(chunk)
            if len(chunk) < 4096:
                break
        return b"".join(chunks)

    def write(self, frame: bytes) -> bool:
        """Send ``frame`` to the connected host; False if it did not fit; True (dropped) with no host."""
        if self.client is None:
            return True
        try:
            return self.client.send(frame) == len(frame)
        except BlockingIOError:
            return False
        except OSError:
            self._drop()
            return True

    def close(self) -> None:
        """Close the host's connection and the listener."""
        self._drop()
        self.listener.close()


def open_link(kind: str = "pty"):
    """The device end of a link of ``kind`` (``pty`` or ``tcp``)."""
    if kind == "pty":
        return PtyEnd()
    if kind == "tcp":
        return TcpEnd()
    raise ValueError(f"link must be one of {', '.join(LINKS)}, got {kind!r}")
