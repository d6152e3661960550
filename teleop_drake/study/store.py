"""A study's per-draw results on disk, stored as each draw finishes, so an interrupted study resumes.

A directory (``OUT/draws`` for ``reproduce``, ``OUT`` for a sweep) holds:

* ``draws.jsonl`` -- one JSON line per finished draw: its key and its whole record (metrics, true
  masses, run statistics).  Python's JSON writes a float as its shortest round-trip repr, so a
  reused draw's numbers are bit for bit those that were computed.  This file is the store.
* ``draws.csv`` -- the same draws, one flat row each (key columns, verdict, MSE and max |e| per
  joint, true masses, the swept fields), for pandas or a spreadsheet: ``pandas.read_csv``.
* ``configs/<hash>.yaml`` -- the config snapshot of every config hash (gains resolved, seed 0).

Each draw is keyed by (label = gain set or sweep point, scenario, seed, config hash): the hash is
of the whole config (gains included, the seed set to 0), so changing a config invalidates exactly
the draws made with it.  A draw computed by other code is not reused either: the ``code`` column is
:func:`code_fingerprint` (the package's source and data files, Drake's and NumPy's versions), so
any change of the code, committed or not, invalidates every draw, and a change of the docs none.  Only complete runs
(status ``complete``: converged, bounded or diverged) are stored; a failed, stalled or interrupted
run is computed again.  Rows are appended with one ``write`` each on a file opened for appending;
a line cut short by a kill is dropped when the store is opened again.
"""

import copy
import csv
import hashlib
import io
import json
import os

import numpy as np

from .. import outputs
from .fingerprint import code_fingerprint

RECORDS_FILE = "draws.jsonl"
CSV_FILE = "draws.csv"
CONFIGS_DIR = "configs"
KEY_COLUMNS = ("key", "label", "scenario", "seed", "config_hash", "code")
#: Columns of draws.csv that describe how a draw ran (wall time, worker), not its result.
RUN_COLUMNS = ("wall_time", "worker_pid", "worker_peak_rss_mb")



def config_hash(config) -> str:
    """16 hex digits of SHA-256 over the config's YAML (:func:`teleop_drake.config.dump_config`) with
    ``simulation.seed`` set to 0: the same for every draw of one config, different for any other field."""
    from ..config import dump_config

    c = copy.deepcopy(config)
    c.simulation.seed = 0
    return hashlib.sha256(dump_config(c).encode()).hexdigest()[:16]


def scenario_of(config) -> str:
    """The scenario part of a study config's name (``scenario2/certified`` -> ``scenario2``)."""
    return str(config.name).split("/")[0]


def draw_key(label: str, scenario: str, seed, chash: str) -> str:
    """The key of one draw: label, scenario, seed and config hash joined by ``|``."""
    return f"{label}|{scenario}|{seed}|{chash}"


def _plain(value):
    """Numpy scalars and arrays as plain Python values (for JSON)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


def csv_columns(n_joints: int, fields=()) -> list:
    """The draws.csv header: the key columns, the swept ``fields``, the result and run columns."""
    cols = list(KEY_COLUMNS) + [f"field:{f}" for f in fields] + ["ok", "status", "verdict"]
    for name in ("mse_e", "max_e", "final_e"):
        cols += [f"{name}{k + 1}" for k in range(n_joints)]
    cols += ["final_error_max", "final_speed_max", "end_time", "diverged_reason"]
    cols += [f"mass_{side}_{k + 1}" for side in ("local", "remote") for k in range(n_joints)]
    return cols + list(RUN_COLUMNS)


def csv_row(entry: dict, columns) -> list:
    """One draws.csv row of a stored entry (``key`` fields, ``fields`` and ``record``)."""
    r, m = entry["record"], entry["record"].get("metrics", {})
    values = {k: entry[k] for k in KEY_COLUMNS}
    values.update({f"field:{k}": v for k, v in entry.get("fields", {}).items()})
    values.update(ok=r.get("ok"), status=m.get("status", ""), verdict=m.get("verdict", ""),
                  final_error_max=m.get("final_error_max"), final_speed_max=m.get("final_speed_max"),
                  end_time=m.get("end_time"), diverged_reason=m.get("diverged_reason", ""),
                  wall_time=r.get("stats", {}).get("wall_time"), worker_pid=r.get("worker", {}).get("pid"),
                  worker_peak_rss_mb=r.get("worker", {}).get("peak_rss_mb"))
    for name, key in (("mse_e", "mse"), ("max_e", "max_abs_error"), ("final_e", "final_abs_error")):
        for k, v in enumerate(m.get(key, [])):
            values[f"{name}{k + 1}"] = v
    for side, masses in r.get("true_masses", {}).items():
        for k, v in enumerate(masses):
            values[f"mass_{side}_{k + 1}"] = v
    return ["" if values.get(c) is None else values.get(c) for c in columns]


def _csv_text(rows, header: bool = False, columns=()) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    if header:
        writer.writerow(columns)
    writer.writerows(rows)
    return buffer.getvalue()


class DrawStore:
    """The per-draw store of one directory (module docstring): open, look up, append, close.

    ``columns``: the draws.csv header (:func:`csv_columns`); if the file on disk has another header
    or fewer rows than ``draws.jsonl`` (a kill between the two appends), draws.csv is rewritten from
    ``draws.jsonl`` atomically when the store opens.  ``code``: the code's fingerprint (default
    :func:`code_fingerprint`; draws of other code are not reused).
    """

    def __init__(self, directory: str, columns, code: str | None = None):
        self.directory, self.columns = directory, list(columns)
        self.code = code or code_fingerprint()
        try:
            os.makedirs(os.path.join(directory, CONFIGS_DIR), exist_ok=True)
        except OSError as exc:
            raise outputs.OutputError("--out", f"cannot create {directory}: {exc.strerror}") from None
        self.entries = self._load()
        self._replaced = False
        self._hashes = set(os.path.splitext(f)[0] for f in os.listdir(os.path.join(directory, CONFIGS_DIR)))
        self._repair_csv()
        self._jsonl = open(os.path.join(directory, RECORDS_FILE), "a", encoding="utf-8")
        self._csv = open(os.path.join(directory, CSV_FILE), "a", encoding="utf-8", newline="")

    def _load(self) -> dict:
        path = os.path.join(self.directory, RECORDS_FILE)
        entries, good, lines = {}, 0, 0
        try:
            with open(path, "rb") as f:
                data = f.read()
        except FileNotFoundError:
            return entries
        for line in data.splitlines(keepends=True):
            if not line.endswith(b"\n"):
                break                      # the last line, cut short by a kill
            try:
                entry = json.loads(line)
                entries[entry["key"]] = entry
            except (ValueError, KeyError, TypeError):
                raise outputs.OutputError("--out", f"{path}: line {len(entries) + 1} is not a stored draw") from None
            good += len(line)
            lines += 1
        if lines > len(entries):        # a draw recomputed (other code): keep its last line only
            outputs.write_text(path, "".join(json.dumps(e) + "\n" for e in entries.values()))
        elif good < len(data):
            with open(path, "r+b") as f:
                f.truncate(good)
        return entries

    def _repair_csv(self) -> None:
        path = os.path.join(self.directory, CSV_FILE)
        try:
            with open(path, newline="", encoding="utf-8") as f:
                lines = list(csv.reader(f))
        except FileNotFoundError:
            lines = []
        if lines and lines[0] == self.columns and len(lines) - 1 == len(self.entries):
            return
        rows = [csv_row(e, self.columns) for e in self.entries.values()]
        outputs.write_text(path, _csv_text(rows, header=True, columns=self.columns))

    def lookup(self, key: str):
        """The stored record of ``key`` if it was computed by this code, else None."""
        entry = self.entries.get(key)
        if entry is None or entry.get("code") != self.code:
            return None
        return entry["record"]

    def snapshot(self, config, chash: str) -> None:
        """Write ``configs/<chash>.yaml`` (the config with seed 0), once per hash, atomically."""
        if chash in self._hashes:
            return
        from ..config import dump_config

        c = copy.deepcopy(config)
        c.simulation.seed = 0
        outputs.write_text(os.path.join(self.directory, CONFIGS_DIR, f"{chash}.yaml"), dump_config(c))
        self._hashes.add(chash)

    def add(self, key_fields: dict, record: dict, fields: dict | None = None) -> bool:
        """Append a finished draw (only a complete run: module docstring); returns whether it was stored.
        The record kept is the JSON round trip of ``record`` (what a later lookup returns)."""
        if not record.get("ok") or record.get("metrics", {}).get("status") != "complete":
            return False
        plain = json.loads(json.dumps(_plain({k: v for k, v in record.items() if k != "arrays"})))
        entry = {**key_fields, "code": self.code, "fields": _plain(fields or {}), "record": plain}
        self._jsonl.write(json.dumps(entry) + "\n")
        self._jsonl.flush()
        self._csv.write(_csv_text([csv_row(entry, self.columns)]))
        self._csv.flush()
        self._replaced |= entry["key"] in self.entries
        self.entries[entry["key"]] = entry
        return True

    def close(self) -> None:
        """Flush both files to disk and close them."""
        for f in (self._jsonl, self._csv):
            if not f.closed:
                f.flush()
                os.fsync(f.fileno())
                f.close()
        if self._replaced:              # draws.csv holds a row per key (draws.jsonl is compacted on open)
            self._repair_csv()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def task_key(task, hashes: dict) -> dict:
    """The key fields of a task's draw; ``hashes`` caches the config hash by config object (the draws
    of one label share one config object, :func:`teleop_drake.study.montecarlo.monte_carlo_tasks`)."""
    chash = hashes.get(id(task.config))
    if chash is None:
        chash = hashes[id(task.config)] = config_hash(task.config)
    scenario = scenario_of(task.config)
    return {"key": draw_key(task.label, scenario, task.seed, chash), "label": task.label, "scenario": scenario,
            "seed": task.seed, "config_hash": chash}


def same_code(record: dict) -> dict:
    """``record``, or a failed record if the worker that computed it runs other code than this process
    (a cluster's workers with another version of the package: its draws would mix with these)."""
    theirs = (record.get("worker") or {}).get("code")
    if not record.get("ok") or theirs in (None, code_fingerprint()):
        return record
    return {**record, "ok": False, "error": f"worker {record['worker'].get('pid')} runs other code (fingerprint "
            f"{theirs}, this process {code_fingerprint()}): install the same version on every worker"}


def run_stored(tasks, store: DrawStore, executor=None, progress: bool = True, desc: str = "draws",
               on_record=None, window: int | None = None, announce=None) -> tuple:
    """Run only the tasks ``store`` has no record of; store each as it finishes.

    Returns (records in task order, number reused).  A reused record is the stored one; a computed
    one is stored and returned as stored (its JSON round trip), so a resumed study's records equal
    an uninterrupted one's.  ``on_record(index, record)`` is called after each computed record is
    stored (a KeyboardInterrupt from it stops the study as Ctrl-C does: :class:`runner.Interrupted`,
    whose ``records`` then hold the reused and finished draws and ``reused`` the number reused).
    ``announce(reused, missing)`` is called before the first run (e.g. to say how many are reused).
    """
    from .runner import Interrupted, run_tasks

    tasks = list(tasks)
    hashes: dict = {}
    keys = [task_key(t, hashes) for t in tasks]
    records = [store.lookup(k["key"]) for k in keys]
    reused = sum(r is not None for r in records)
    missing = [i for i, r in enumerate(records) if r is None]
    for i in missing:
        store.snapshot(tasks[i].config, keys[i]["config_hash"])
    if announce is not None:
        announce(reused, len(missing))

    def keep(j, record):
        i = missing[j]
        record = same_code(record)
        if store.add(keys[i], record, getattr(tasks[i], "fields", None)):
            record = store.entries[keys[i]["key"]]["record"]
        records[i] = record
        if on_record is not None:
            on_record(i, record)

    try:
        done = run_tasks([tasks[i] for i in missing], executor, progress, desc, keep, window)
    except Interrupted as stop:
        for j, r in enumerate(stop.records):
            if records[missing[j]] is None:
                records[missing[j]] = r
        stopped = Interrupted(records)
        stopped.reused = reused
        raise stopped from None
    for j, r in enumerate(done):
        if records[missing[j]] is None:
            records[missing[j]] = r
    return records, reused
