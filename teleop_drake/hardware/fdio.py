"""Reads of a serial port (a tty, a pty, a socket) that never wait on the kernel (Section 4.2's
host and device loops).

A non-blocking ``read()`` of a tty with nothing in its line discipline's queue does not simply
return EAGAIN: Linux's ``n_tty_read`` first waits for the port's pending input work
(``tty_buffer_flush_work``), which runs in a kernel worker thread at normal priority.  On a loaded
machine that worker can wait tens of milliseconds for a CPU, and the reader waits with it -- even
a SCHED_FIFO control loop, and even with ``O_NONBLOCK`` (see docs/hardware.md, "Load").  Asking
the queue's length first (``FIONREAD``, which does not wait for that work) and reading only what
is there keeps a read as short as the copy.
"""

from __future__ import annotations

import array
import fcntl
import os
import termios

CHUNK = 4096


def bytes_waiting(fd: int) -> int:
    """Bytes ready in ``fd``'s input queue (``FIONREAD``/``TIOCINQ``; never waits)."""
    buf = array.array("i", [0])
    fcntl.ioctl(fd, termios.FIONREAD, buf, True)
    return buf[0]


def read_waiting(fd: int) -> bytes:
    """Every byte already queued on ``fd`` (non-blocking), ``b""`` when none: read only what
    :func:`bytes_waiting` reports, so a tty read never waits on the kernel's input worker.
    OSError as from ``os.read``; an end of file (peer closed a socket) reads as ``b""``."""
    chunks = []
    while True:
        n = bytes_waiting(fd)
        if n <= 0:
            break
        try:
            chunk = os.read(fd, min(n, CHUNK))
        except BlockingIOError:
            break
        if not chunk:
            break
        chunks.append(chunk)
        if n <= CHUNK:
            break
    return b"".join(chunks)
