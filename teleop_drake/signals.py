"""Termination signals: one handler for every command.

Ctrl-C (SIGINT), SIGTERM and SIGHUP mean the same thing to every ``teleop-drake`` command: stop at
the next safe point, disable what must be disabled, save what was computed and mark it.
:func:`forwarded` (entered once, by :func:`teleop_drake.cli.main`) forwards SIGTERM and SIGHUP to
whatever SIGINT handling is active at that moment, so each command's Ctrl-C path serves all three
signals and no command installs a handler of its own for them.

:class:`Deferred` is that Ctrl-C path for long loops: the first signal only sets a flag (and calls
an optional ``on_request``, e.g. to disable motors at once), which the loop honours between steps —
never raised inside a Drake or pybind11 callback.  A second signal raises ``KeyboardInterrupt``
unless ``escalate=False`` (cleanup that must not be cut short).

Worker processes started with :func:`teleop_drake.workers.spawn_pool` ignore SIGINT and die with
their parent (Linux ``PR_SET_PDEATHSIG``), so a signal leaves no process behind.
"""

from __future__ import annotations

import contextlib
import signal
import threading
import time

#: The signals that end a command cleanly (those that exist on this platform).
TERMINATION = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))

_last: list[str] = []
_forwarding: list[str] = []     # the name of the signal being forwarded to the SIGINT handler, while it runs


def last_signal() -> str | None:
    """Name of the last termination signal received under :func:`forwarded` or :class:`Deferred`
    (``"SIGTERM"`` …), or ``None``; statuses and logs say which signal ended a run."""
    return _last[-1] if _last else None


def _name(signum) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return str(signum)


def _note(name: str) -> None:
    _last[:] = [name]


def _forward(signum, frame):
    """SIGTERM/SIGHUP: run the SIGINT handler that is active now (a non-callable one — default or
    ignored — becomes ``KeyboardInterrupt``, so a background job's ignored SIGINT cannot swallow it)."""
    name = _name(signum)
    _note(name)
    handler = signal.getsignal(signal.SIGINT)
    if callable(handler) and handler is not signal.default_int_handler:
        _forwarding.append(name)
        try:
            handler(signal.SIGINT, frame)
        finally:
            _forwarding.pop()
        return
    raise KeyboardInterrupt


def _on_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def forwarded():
    """While inside, SIGTERM and SIGHUP act as Ctrl-C (see the module docstring); the handlers found
    are restored on exit, so an in-process call leaves nothing behind.  A no-op off the main thread.
    A SIGINT that the parent shell set to be ignored (a background job) is made to interrupt again."""
    if not _on_main_thread():
        yield
        return
    previous = {}
    try:
        for sig in TERMINATION:
            if sig == signal.SIGINT:
                if signal.getsignal(sig) == signal.SIG_IGN:
                    previous[sig] = signal.signal(sig, signal.default_int_handler)
            else:
                previous[sig] = signal.signal(sig, _forward)
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


class Deferred:
    """A termination signal as a request, for a loop that checks :attr:`requested` between steps.

    ``with Deferred() as stop: ... if stop.requested: break``.  The first SIGINT (or a forwarded
    SIGTERM/SIGHUP) sets :attr:`requested`, records :attr:`signal` and the time in :attr:`times`, and
    calls ``on_request()`` if given (kept short: it runs in the signal handler).  A second one raises
    ``KeyboardInterrupt`` when ``escalate`` is true, else it is only recorded.  Off the main thread
    nothing is installed and :attr:`requested` stays settable by hand (:meth:`request`)."""

    def __init__(self, on_request=None, escalate: bool = True):
        self.on_request = on_request
        self.escalate = escalate
        self.requested = False
        self.signal: str | None = None
        self.times: list[float] = []
        self._previous = None

    def request(self, name: str = "request") -> None:
        """Ask the loop to stop, as a signal would (an e-stop key, a test, a monitor)."""
        first = not self.requested
        self.requested = True
        self.signal = self.signal or name
        self.times.append(time.perf_counter())
        if first and self.on_request is not None:
            self.on_request()

    def _handle(self, signum, frame):
        name = _forwarding[-1] if _forwarding else _name(signum)
        _note(name)
        if self.requested and self.escalate:
            raise KeyboardInterrupt
        self.request(name)

    def __bool__(self) -> bool:
        return self.requested

    def __enter__(self):
        if _on_main_thread():
            try:
                self._previous = signal.signal(signal.SIGINT, self._handle)
            except (ValueError, OSError):
                self._previous = None
        return self

    def __exit__(self, *exc):
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous = None
        return False
