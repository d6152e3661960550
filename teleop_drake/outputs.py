"""Output directories and files: checked before work starts, locked, written atomically.

:func:`open_output_dir` creates the directory, proves it writable and takes an exclusive lock
(``.teleop-drake.lock``, released when the process ends) so two runs cannot interleave their
files.  Every file is written to a temporary name and renamed, so a reader sees a whole file or
none; a full disk is a one-line :class:`OutputError` naming the file.
"""

from __future__ import annotations

import fcntl
import io
import json
import os

import numpy as np

from .errors import ConfigError

LOCK_NAME = ".teleop-drake.lock"


class OutputError(ConfigError):
    """An output file or directory cannot be written (the message names it and why)."""


class OutputDir:
    """A checked, locked output directory; :meth:`close` (or process exit) releases the lock."""

    def __init__(self, path: str, lock_file):
        self.path = path
        self._lock = lock_file

    def file(self, name: str) -> str:
        """The path of ``name`` inside the directory."""
        return os.path.join(self.path, name)

    def close(self) -> None:
        """Release the lock."""
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def open_output_dir(path: str, option: str = "--out") -> OutputDir:
    """Create ``path`` if needed, check it is a writable directory and lock it (OutputError on ``option``)."""
    if not isinstance(path, str) or not path:
        raise OutputError(option, "needs a directory path")
    if os.path.exists(path) and not os.path.isdir(path):
        raise OutputError(option, f"{path} exists and is not a directory")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise OutputError(option, f"cannot create {path}: {exc.strerror}") from None
    probe = os.path.join(path, f".write-test-{os.getpid()}")
    try:
        with open(probe, "w") as f:
            f.write("x")
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(option, f"{path} is not writable: {exc.strerror}") from None
    lock = open(os.path.join(path, LOCK_NAME), "w")
    try:
        fcntl.flock(lock.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        lock.close()
        raise OutputError(option, f"{path} is in use by another teleop-drake run (lock {LOCK_NAME})") from None
    lock.write(f"{os.getpid()}\n")
    lock.flush()
    return OutputDir(path, lock)


def write_bytes_atomic(path: str, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file, fsync and rename (OutputError on failure)."""
    tmp = f"{path}.partial-{os.getpid()}"
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        raise OutputError("output", f"cannot write {path}: {exc.strerror}") from None
    finally:
        if os.path.exists(tmp):
            try:
                os.unlink(tmp)
            except OSError:
                pass


def write_text(path: str, text: str) -> None:
    """Write a text file atomically."""
    write_bytes_atomic(path, text.encode("utf-8"))


def write_json(path: str, doc) -> None:
    """Write a JSON document atomically (NumPy scalars and arrays as plain numbers and lists)."""
    write_text(path, json.dumps(doc, indent=2, default=_json_default) + "\n")


def write_npz(path: str, arrays: dict) -> None:
    """Write arrays as one ``.npz`` atomically."""
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    write_bytes_atomic(path, buffer.getvalue())


def _json_default(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)
