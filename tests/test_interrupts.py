"""Ctrl-C keeps what was computed: ``simulate`` and ``reproduce`` stop, save, mark the output
``interrupted`` and exit 130.  (How fast they stop is measured in the closing notes, not asserted:
the machine is shared.)"""

import json
import os
import pickle
import signal
import subprocess
import sys
import time

import numpy as np

CLI = [sys.executable, "-m", "teleop_drake.cli"]


def _start(args, tmp_path):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    log = open(tmp_path / "stdout.txt", "w")
    return subprocess.Popen(CLI + args, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=tmp_path), log


def _wait_for(predicate, timeout=120.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.2)
    return False


def test_sigint_during_simulate_saves_the_simulated_part(tmp_path):
    out = tmp_path / "run"
    proc, log = _start(["simulate", "--duration", "20000", "--quiet", "--out", str(out)], tmp_path)
    try:
        # the first checkpoint (every 10 s of wall time) is written while the run goes on
        assert _wait_for(lambda: (out / "metrics.json").exists(), timeout=300)
        checkpoint = json.loads((out / "metrics.json").read_text())
        assert checkpoint["status"] == "partial"
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=120) == 130
    finally:
        proc.kill()
        log.close()
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "interrupted"
    assert metrics["verdict"] == "interrupted"
    data = np.load(out / "trajectory.npz")
    assert checkpoint["end_time"] <= data["t"][-1] < 20000    # at least what the checkpoint held
    assert data["t"][-1] == metrics["end_time"]


def test_sigint_during_reproduce_keeps_the_finished_runs(tmp_path):
    out = tmp_path / "study"
    partial = out / "runs.partial.pkl"
    proc, log = _start(["reproduce", "--quick", "--quiet", "--out", str(out)], tmp_path)
    try:
        assert _wait_for(lambda: partial.exists() and partial.stat().st_size > 0, timeout=300)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=120) == 130
    finally:
        proc.kill()
        log.close()
    with open(out / "runs.pkl", "rb") as f:
        state = pickle.load(f)
    assert state["status"] == "interrupted"
    records = list(state["records"].values()) + state["mc_records"]
    finished = [r for r in records if r["ok"]]
    assert finished                                        # the runs done before Ctrl-C are kept
    assert any(r.get("interrupted") for r in records)      # the rest are marked, not silently dropped
    assert "interrupted" in (out / "REPORT.md").read_text()
