"""Reusing an output directory: a complete result is never replaced by a partial one, a directory
never mixes two runs, other commands' entries are left alone, and no lock file stays behind
(teleop_drake.outputs.start_run), over random sequences of runs (Hypothesis)."""

import json
import os

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from teleop_drake.outputs import LOCK_NAME, MANIFEST, STAGING, STAGING_MARK, OutputError, json_status, start_run

LAYOUT = ("data.npz", "*.png", "figures")


def _complete(path):
    return json_status(path) == "complete"


def _run(out, run_id, complete, files, write_marker=True):
    """One run writing ``files`` (names, and "figures" as a directory) and its metrics.json."""
    run = start_run(str(out), LAYOUT, "metrics.json", _complete)
    for name in files:
        if name == "figures":
            os.makedirs(os.path.join(run.path, name))
            with open(os.path.join(run.path, name, "a.svg"), "w") as f:
                f.write(run_id)
        else:
            with open(os.path.join(run.path, name), "w") as f:
                f.write(run_id)
    if write_marker:
        with open(os.path.join(run.path, "metrics.json"), "w") as f:
            json.dump({"status": "complete" if complete else "interrupted", "run": run_id}, f)
    return run, run.finish(complete)


def _run_ids(directory):
    """The run ids found in every file of ``directory`` (not descending into partial/)."""
    ids = set()
    for root, dirs, files in os.walk(directory):
        dirs[:] = [d for d in dirs if d != STAGING]
        for name in files:
            if name in ("foreign.txt", STAGING_MARK, MANIFEST) or root.endswith("foreign"):
                continue
            with open(os.path.join(root, name)) as f:
                text = f.read()
            ids.add(json.loads(text)["run"] if name == "metrics.json" else text)
    return ids


runs = st.lists(st.tuples(st.booleans(), st.lists(st.sampled_from(["data.npz", "a.png", "b.png", "figures"]),
                                                  unique=True)), min_size=1, max_size=5)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(sequence=runs)
def test_reused_directory_holds_one_run_and_never_loses_a_complete_one(tmp_path, sequence):
    out = tmp_path / f"out{abs(hash(str(sequence)))}"
    os.makedirs(out / "foreign", exist_ok=True)
    (out / "foreign.txt").write_text("another command's")
    last_complete = None
    for k, (complete, files) in enumerate(sequence):
        run_id = f"run{k}"
        _, where = _run(out, run_id, complete, files)
        if complete or last_complete is None:
            assert where == str(out)
            assert _run_ids(out) == {run_id}                     # one run, no stale file of an earlier one
            assert set(os.listdir(out)) - {"foreign", "foreign.txt", MANIFEST} == set(files) | {"metrics.json"}
            assert set((out / MANIFEST).read_text().split()) == set(files) | {"metrics.json"}   # what it placed
            if complete:
                last_complete = run_id
        else:
            assert where == os.path.join(str(out), STAGING)
            assert _run_ids(out) == {last_complete}               # the complete result is untouched
            assert _run_ids(out / STAGING) == {run_id}            # the partial one beside it
        assert (out / "foreign.txt").read_text() == "another command's"
        assert not (out / LOCK_NAME).exists()


def test_partial_beside_a_complete_result_is_said(tmp_path):
    _run(tmp_path, "first", True, ["data.npz"])
    run, where = _run(tmp_path, "second", False, ["data.npz"])
    assert "holds a complete result" in run.message


def test_a_run_that_wrote_nothing_leaves_the_directory_unchanged(tmp_path):
    _run(tmp_path, "first", False, ["data.npz"])
    run, where = _run(tmp_path, "second", False, [], write_marker=False)
    assert where == ""
    assert _run_ids(tmp_path) == {"first"}


def test_partial_run_over_a_partial_one_replaces_it(tmp_path):
    _run(tmp_path, "first", False, ["data.npz", "a.png"])
    _run(tmp_path, "second", False, ["data.npz"])
    assert sorted(os.listdir(tmp_path)) == [MANIFEST, "data.npz", "metrics.json"]


def test_a_run_ended_by_an_exception_is_placed_as_partial(tmp_path):
    _run(tmp_path, "first", True, ["data.npz"])
    with pytest.raises(KeyboardInterrupt):
        with start_run(str(tmp_path), LAYOUT, "metrics.json", _complete) as run:
            (tmp_path / STAGING / "data.npz").write_text("second")
            raise KeyboardInterrupt
    assert (tmp_path / "data.npz").read_text() == "first"
    assert (tmp_path / STAGING / "data.npz").read_text() == "second"
    assert not (tmp_path / LOCK_NAME).exists()


def test_the_directory_is_locked_during_a_run(tmp_path):
    run = start_run(str(tmp_path), LAYOUT, "metrics.json", _complete)
    with pytest.raises(OutputError, match="in use"):
        start_run(str(tmp_path), LAYOUT, "metrics.json", _complete)
    run.finish(True)
    start_run(str(tmp_path), LAYOUT, "metrics.json", _complete).finish(True)   # released


def test_a_users_own_partial_directory_is_never_removed(tmp_path):
    (tmp_path / STAGING).mkdir()
    (tmp_path / STAGING / "thesis.tex").write_text("the user's own")
    with pytest.raises(OutputError, match="not a teleop-drake run's"):
        start_run(str(tmp_path), LAYOUT, "metrics.json", _complete)
    assert (tmp_path / STAGING / "thesis.tex").read_text() == "the user's own"
    assert not (tmp_path / LOCK_NAME).exists()


def _file_size_limit(limit: int):
    """A child process whose files cannot grow beyond ``limit`` bytes (EFBIG, as a full disk gives ENOSPC)."""
    import resource
    import signal

    def apply():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return apply


@pytest.mark.parametrize("command", [["simulate", "--duration", "3", "--plot", "--quiet"],
                                     ["reproduce", "--quick", "--quiet", "--runs", "1", "--no-replays"]],
                         ids=["simulate-plot", "reproduce"])
def test_a_full_disk_at_any_writer_is_one_line(tmp_path, command):
    """Files that cannot grow past 20 kB (the trajectory, a figure, the study's record stream): one line,
    exit 3, no traceback; the output directory is left without a complete marker."""
    import subprocess
    import sys

    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "teleop_drake.cli", *command, "--out", str(out)],
                          preexec_fn=_file_size_limit(20_000), capture_output=True, text=True, timeout=900)
    err = proc.stderr.strip().splitlines()
    assert proc.returncode == 3, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert err[-1].startswith("teleop-drake: error: cannot write") and "File too large" in err[-1]
    assert not (out / "REPORT.md").exists() and not (out / "metrics.json").exists()


def test_out_beside_user_files_is_refused_and_keeps_them(tmp_path, monkeypatch):
    """``simulate --plot --out .`` in a directory holding a user's own positions.png: refused before the
    run (one line naming it), the file untouched; a run's own files are replaced by its next run."""
    from teleop_drake.cli import main

    mine = tmp_path / "positions.png"
    mine.write_bytes(b"the user's own figure")
    (tmp_path / "notes.txt").write_text("not in the layout")
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "--duration", "0.5", "--plot", "--quiet", "--out", "."]) == 3
    assert mine.read_bytes() == b"the user's own figure"
    assert not (tmp_path / "metrics.json").exists()
    mine.unlink()
    assert main(["simulate", "--duration", "0.5", "--plot", "--quiet", "--out", "."]) == 0
    assert main(["simulate", "--duration", "0.5", "--quiet", "--out", "."]) == 0     # its own figures go
    assert not (tmp_path / "positions.png").exists()
    assert (tmp_path / "notes.txt").read_text() == "not in the layout"
