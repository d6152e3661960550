"""Output directories and files: checked before work starts, locked, written atomically, never mixed.

:func:`open_output_dir` creates the directory, proves it writable and takes an exclusive lock
(``.teleop-drake.lock``, removed when the run ends) so two runs cannot interleave their files.
Every file is written to a temporary name and renamed, so a reader sees a whole file or none; a
full disk is a one-line :class:`OutputError` naming the file.

:func:`start_run` adds the rule that a directory holds one run, and that a complete result is
never replaced by a partial one.  A run writes into the staging directory ``OUT/partial/``
(checkpoints included); :meth:`Run.finish` then

* moves the run's files into ``OUT`` if the run is complete, or if ``OUT`` holds no complete
  result: files of an earlier run that this one did not write (the command's ``layout``: e.g. a
  figure of an earlier ``--plot``) are removed first, and the file that marks a run complete
  (``marker``: ``metrics.json``, ``REPORT.md``) is moved last, so a reader never sees a complete
  marker over a mixture;
* else keeps the partial run in ``OUT/partial/`` beside the complete result, and says so.

Entries of ``OUT`` outside the layout (e.g. ``analysis/out/table2/``, another command's output)
are never touched, and a run never deletes or replaces a file it did not write: the entries a run
places are listed in ``OUT/.teleop-drake-run``, and a directory that holds an entry of the layout
that no run wrote (a user's own ``positions.png`` with ``--out .``) is refused before the run starts.
A directory of an earlier version's run (its marker there, no list) counts as that run's.
Termination signals are held back while the files move.
"""

from __future__ import annotations

import atexit
import contextlib
import fcntl
import fnmatch
import io
import json
import os
import shutil
import signal
import warnings

import numpy as np

from .errors import ConfigError

LOCK_NAME = ".teleop-drake.lock"
STAGING = "partial"
STAGING_MARK = ".teleop-drake-staging"     # inside OUT/partial/: the directory is a run's, not the user's
MANIFEST = ".teleop-drake-run"             # in OUT: the entries the last run placed there, one per line


class OutputError(ConfigError):
    """An output file or directory cannot be written (the message names it and why)."""


class OutputDir:
    """A checked, locked output directory; :meth:`close` (or process exit) releases the lock and
    removes the lock file."""

    def __init__(self, path: str, lock_file):
        self.path = path
        self._lock = lock_file

    def file(self, name: str) -> str:
        """The path of ``name`` inside the directory."""
        return os.path.join(self.path, name)

    def close(self) -> None:
        """Remove the lock file and release the lock."""
        if self._lock is not None:
            with contextlib.suppress(OSError):
                os.unlink(os.path.join(self.path, LOCK_NAME))   # while still holding it (see _lock_dir)
            self._lock.close()
            self._lock = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _lock_dir(path: str, option: str):
    """The locked lock file of ``path``.  The file is removed by its holder before release, so a
    lock taken on a file that was meanwhile unlinked is retried on the new one."""
    name = os.path.join(path, LOCK_NAME)
    for _ in range(100):
        lock = open(name, "a")
        try:
            fcntl.flock(lock.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            raise OutputError(option, f"{path} is in use by another teleop-drake run (lock {LOCK_NAME})") from None
        try:
            same = os.stat(name).st_ino == os.fstat(lock.fileno()).st_ino
        except FileNotFoundError:
            same = False
        if same:
            lock.truncate(0)
            lock.write(f"{os.getpid()}\n")
            lock.flush()
            return lock
        lock.close()
    raise OutputError(option, f"{path}: cannot take the lock {LOCK_NAME}")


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
    out = OutputDir(path, _lock_dir(path, option))
    atexit.register(out.close)          # the lock file goes even if the command ends by an exception
    return out


@contextlib.contextmanager
def signals_held():
    """Hold SIGINT, SIGTERM and SIGHUP back (delivered when the block ends): for the few renames
    that must not stop halfway."""
    held = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}
    try:
        previous = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    except (AttributeError, ValueError, OSError):   # not the main thread / no pthread_sigmask
        yield
        return
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def _remove(path: str) -> None:
    if os.path.isdir(path) and not os.path.islink(path):
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)


def _has_files(path: str) -> bool:
    for root, _, files in os.walk(path):
        if [f for f in files if not (root == path and f == STAGING_MARK)]:
            return True
    return False


class Run:
    """One run's output directory (module docstring): write into :attr:`path` (``OUT/partial/``),
    then :meth:`finish`.  :attr:`out` is ``OUT``; :attr:`result_dir` where the result ended up."""

    def __init__(self, out: OutputDir, layout, marker: str, is_complete):
        self.out = out.path
        self._dir = out
        self.layout = tuple(layout) + (marker,)
        self.marker = marker
        self.is_complete = is_complete
        self.path = os.path.join(out.path, STAGING)
        self.result_dir = None
        self.message = ""
        if os.path.lexists(self.path):
            if not os.path.isfile(os.path.join(self.path, STAGING_MARK)):   # e.g. the user's own, with --out .
                raise OutputError("--out", f"{self.path} exists and is not a teleop-drake run's staging directory; "
                                  f"move it or choose another --out")
            if _has_files(self.path):
                warnings.warn(f"{self.path}: removing the partial result of an earlier run (this run replaces it)")
            _remove(self.path)
        self._refuse_foreign()
        os.makedirs(self.path)
        with open(os.path.join(self.path, STAGING_MARK), "w") as f:
            f.write(f"{os.getpid()}\n")

    def _earlier_entries(self) -> set | None:
        """The entries an earlier run placed in OUT (its manifest), or None if no run left a list."""
        try:
            with open(os.path.join(self.out, MANIFEST), encoding="utf-8") as f:
                return {line.strip() for line in f if line.strip()}
        except (OSError, UnicodeDecodeError):
            return None

    def _refuse_foreign(self) -> None:
        """OutputError if OUT holds an entry of this command's layout that no run wrote (a user's file)."""
        earlier = self._earlier_entries()
        if earlier is None and os.path.lexists(os.path.join(self.out, self.marker)):
            return                                    # an earlier version's run: its files are its own
        foreign = sorted(n for n in os.listdir(self.out) if self.owns(n) and n not in (earlier or set()))
        if foreign:
            self._dir.close()
            shown = ", ".join(foreign[:4]) + (f" and {len(foreign) - 4} more" if len(foreign) > 4 else "")
            raise OutputError("--out", f"{self.out} holds {shown}, which no teleop-drake run wrote; a run would "
                              f"replace them: move them or choose another --out")

    def owns(self, name: str) -> bool:
        """Whether an entry of OUT named ``name`` belongs to this command's layout."""
        return name not in (STAGING, LOCK_NAME, STAGING_MARK) and any(fnmatch.fnmatch(name, p) for p in self.layout)

    def finish(self, complete: bool) -> str:
        """Place the run (module docstring) and release the directory; returns where the result is
        (OUT, OUT/partial, or "" if the run wrote nothing).  :attr:`message` says what was done."""
        if self.result_dir is not None:
            return self.result_dir
        with signals_held():
            try:
                if not _has_files(self.path):
                    _remove(self.path)
                    self.result_dir, self.message = "", f"nothing was computed; {self.out} is unchanged"
                elif complete or not self.is_complete(self.out):
                    self._commit()
                    self.result_dir = self.out
                    self.message = "" if complete else f"{self.out} holds this run's partial result, marked as such"
                else:
                    self.result_dir = self.path
                    self.message = (f"{self.out} holds a complete result, kept as it was; this run's partial "
                                    f"result is in {self.path}")
            finally:
                self._dir.close()
        return self.result_dir

    def _commit(self) -> None:
        new = [n for n in os.listdir(self.path) if self.owns(n)]
        self._write_manifest(new + sorted(self._earlier_entries() or ()))   # cut while moving: all are ours
        marker = os.path.join(self.out, self.marker)
        _remove(marker)                               # no complete marker over a mixture, even if cut here
        for name in os.listdir(self.out):
            if self.owns(name) and name not in new:
                _remove(os.path.join(self.out, name))  # an earlier run's file that this run did not write
        for name in sorted(new, key=lambda n: n == self.marker):
            src, dst = os.path.join(self.path, name), os.path.join(self.out, name)
            if os.path.isdir(dst) and not os.path.islink(dst):
                old = os.path.join(self.out, f".old-{os.getpid()}-{name}")
                os.replace(dst, old)
                os.replace(src, dst)
                _remove(old)
            else:
                os.replace(src, dst)
        self._write_manifest(new)
        _remove(self.path)

    def _write_manifest(self, names) -> None:
        write_text(os.path.join(self.out, MANIFEST), "".join(f"{n}\n" for n in sorted(set(names))))

    def close(self) -> None:
        """End the run as partial if :meth:`finish` was not called (e.g. on an exception)."""
        self.finish(False)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def start_run(path: str, layout, marker: str, is_complete, option: str = "--out") -> Run:
    """Open, lock and stage the output directory ``path`` of one run (module docstring).
    ``layout``: the names (or glob patterns) of the entries the command writes; ``marker``: the entry written last
    that marks a run complete; ``is_complete(dir)``: whether ``dir`` holds a complete result."""
    out = open_output_dir(path, option)
    try:
        return Run(out, layout, marker, is_complete)
    except OSError as exc:
        out.close()
        raise OutputError(option, f"cannot create {os.path.join(path, STAGING)}: {exc.strerror}") from None
    except BaseException:
        out.close()
        raise


def json_status(path: str, name: str = "metrics.json") -> str:
    """The ``status`` of the JSON file ``name`` in ``path`` ("" if it is missing or unreadable)."""
    try:
        with open(os.path.join(path, name)) as f:
            return str(json.load(f).get("status", ""))
    except (OSError, ValueError, AttributeError):
        return ""


#: What ``simulate`` and ``teleop`` write into ``--out`` (``save_run``, ``--plot``, ``--replay``);
#: ``metrics.json`` (its ``status``) marks the result.  Exact names, no wildcards: a user's own
#: files in the directory (``--out .``) are never taken for an earlier run's.
RUN_LAYOUT = ("config.yaml", "trajectory.npz", "replay.html",
              *(f"{name}.{ext}" for name in ("delays", "forces", "positions", "velocities", "torques")
                for ext in ("png", "svg")))


def start_trajectory_run(path: str, option: str = "--out") -> Run:
    """:func:`start_run` for ``simulate`` / ``teleop``: complete means ``metrics.json`` says so."""
    return start_run(path, RUN_LAYOUT, "metrics.json", lambda d: json_status(d) == "complete", option)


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
