"""The one termination handler (teleop_drake/signals.py): SIGTERM and SIGHUP act as Ctrl-C, the
handlers found are restored, and worker processes die with their parent."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from teleop_drake import signals


def _kill_self(sig) -> None:
    os.kill(os.getpid(), sig)
    time.sleep(0.01)   # the handler runs at the next bytecode boundary; give it one


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_a_termination_signal_sets_the_deferred_flag_and_names_itself(sig):
    with signals.forwarded(), signals.Deferred() as stop:
        _kill_self(sig)
        assert stop.signal == signal.Signals(sig).name


def test_the_first_signal_does_not_raise_and_requests_a_stop():
    with signals.forwarded(), signals.Deferred() as stop:
        _kill_self(signal.SIGTERM)
        assert stop.requested


def test_a_second_signal_raises_keyboard_interrupt():
    with pytest.raises(KeyboardInterrupt):
        with signals.forwarded(), signals.Deferred():
            _kill_self(signal.SIGTERM)
            _kill_self(signal.SIGHUP)


def test_without_escalation_a_second_signal_is_only_recorded():
    with signals.forwarded(), signals.Deferred(escalate=False) as stop:
        _kill_self(signal.SIGTERM)
        _kill_self(signal.SIGINT)
        assert len(stop.times) == 2


def test_on_request_runs_once_at_the_first_signal():
    calls = []
    with signals.forwarded(), signals.Deferred(on_request=lambda: calls.append(1), escalate=False):
        _kill_self(signal.SIGTERM)
        _kill_self(signal.SIGTERM)
    assert calls == [1]


def test_sigterm_outside_a_deferred_loop_raises_keyboard_interrupt():
    with pytest.raises(KeyboardInterrupt):
        with signals.forwarded():
            _kill_self(signal.SIGTERM)


def test_forwarded_restores_the_handlers_it_found():
    before = {sig: signal.getsignal(sig) for sig in signals.TERMINATION}
    with signals.forwarded(), signals.Deferred():
        pass
    assert {sig: signal.getsignal(sig) for sig in signals.TERMINATION} == before


def test_last_signal_names_the_forwarded_signal():
    with signals.forwarded(), signals.Deferred():
        _kill_self(signal.SIGHUP)
    assert signals.last_signal() == "SIGHUP"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:   # a zombie (ended, not yet reaped by init) counts as ended
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_a_worker_process_dies_with_its_killed_parent(tmp_path):
    """SIGKILL gives the parent no chance to stop its pool: the kernel must end the worker."""
    script = textwrap.dedent("""
        import os, sys, time
        from teleop_drake.workers import spawn_pool
        if __name__ == "__main__":
            pool = spawn_pool(1)
            print(pool.submit(os.getpid).result(), flush=True)
            time.sleep(600)
    """)
    path = tmp_path / "parent.py"
    path.write_text(script)
    parent = subprocess.Popen([sys.executable, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        worker = int(parent.stdout.readline())
        assert _alive(worker)
        parent.kill()
        parent.wait()
        deadline = time.monotonic() + 60.0      # generous: only the event matters, not its speed
        while _alive(worker) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _alive(worker)
    finally:
        parent.kill()
