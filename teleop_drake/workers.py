"""Local worker processes: a ``spawn`` process pool and stopping it at once.

``spawn``, not ``fork``: Drake is not fork-safe once its threads run.  Spawned workers re-import the
caller's main module, so a script that starts a pool needs the ``if __name__ == "__main__":`` guard
(the command line has it).
"""

import concurrent.futures as cf
import multiprocessing
import os
import signal


PR_SET_PDEATHSIG = 1   # linux/prctl.h


def _die_with_parent() -> None:
    """Linux: the kernel sends this process SIGTERM when its parent ends, however the parent ends
    (even SIGKILL), so no worker outlives the command that started it.  Elsewhere a no-op."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass
    if os.getppid() == 1:      # the parent already ended before prctl took effect
        os._exit(1)


def _init_worker(ignore_sigint: bool) -> None:
    _die_with_parent()
    if ignore_sigint:
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def spawn_pool(workers: int | None = None, ignore_sigint: bool = False) -> cf.ProcessPoolExecutor:
    """A ``ProcessPoolExecutor`` of ``workers`` spawned processes (default: all cores).
    ``ignore_sigint``: the workers ignore Ctrl-C, leaving it to the parent (which then calls
    :func:`stop_workers`), so they print no traceback of their own.  Workers always die with the
    parent (:func:`_die_with_parent`)."""
    return cf.ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1,
                                  mp_context=multiprocessing.get_context("spawn"),
                                  initializer=_init_worker, initargs=(ignore_sigint,))


def stop_workers(executor) -> None:
    """Cancel what has not started and end the local worker processes at once (not waiting for the
    queued work, as ``shutdown()`` would)."""
    processes = list((getattr(executor, "_processes", None) or {}).values())   # shutdown() forgets them
    for process in processes:
        try:
            process.terminate()
        except (OSError, AttributeError):
            pass
    executor.shutdown(wait=False, cancel_futures=True)
