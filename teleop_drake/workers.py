"""Local worker processes: a ``spawn`` process pool and stopping it at once.

``spawn``, not ``fork``: Drake is not fork-safe once its threads run.  Spawned workers re-import the
caller's main module, so a script that starts a pool needs the ``if __name__ == "__main__":`` guard
(the command line has it).
"""

import concurrent.futures as cf
import multiprocessing
import os
import signal


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def spawn_pool(workers: int | None = None, ignore_sigint: bool = False) -> cf.ProcessPoolExecutor:
    """A ``ProcessPoolExecutor`` of ``workers`` spawned processes (default: all cores).
    ``ignore_sigint``: the workers ignore Ctrl-C, leaving it to the parent (which then calls
    :func:`stop_workers`), so they print no traceback of their own."""
    return cf.ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1,
                                  mp_context=multiprocessing.get_context("spawn"),
                                  initializer=_ignore_sigint if ignore_sigint else None)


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
