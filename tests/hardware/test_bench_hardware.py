"""The hardware benchmark end to end (emulator process + real-time run + simulation): slow."""

import json
import os
import subprocess
import sys

import pytest

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))


@pytest.mark.slow
def test_bench_hardware_runs(tmp_path):
    result = subprocess.run([sys.executable, os.path.join(REPO, "benchmarks", "bench_hardware.py"),
                             "--duration", "3", "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["stop_reason"] == "completed"
    assert report["periods"] >= 590
    assert report["estimation_error"]["local"]["q"]["rms"][0] < 0.05
    for side in ("local", "remote"):
        assert report["links"][side]["crc_errors"] == 0
