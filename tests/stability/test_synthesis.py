"""Synthesis on a tiny grid: rejection by the spectrum, certification, confirmation, preset round trip."""

import os

import numpy as np
import pytest

from teleop_drake.gains import load_gains
from teleop_drake.stability.model import LoopGains
from teleop_drake.stability.synthesis import candidate_grid, save_synthesis, synthesize

TWO = [LoopGains.symmetric(-1, -12, -1.5, -0.01), LoopGains.symmetric(-1, -50, -0.5, -0.01)]


def test_tiny_grid_synthesis(tmp_path):
    res = synthesize(candidates=TWO, n_global=1, n_confirm=1, simulate_duration=20.0, confirm_grid=2)
    assert res.n_candidates == 2
    assert res.n_spectrum_stable == 1
    labels = [c.gains.label() for c in res.ranked]
    assert "(-1, -12, -1.5, -0.01)" not in labels  # Table II: unstable, rejected
    best = res.best()
    assert best is not None
    assert best.strength in ("frozen", "global")
    assert best.spectrum_grid_max < 0  # confirmed by the spectrum
    assert best.simulation.get("confirmed") is not None
    assert not best.simulation["diverged"]
    path, js = save_synthesis(res, "tiny-test", str(tmp_path))
    assert os.path.isfile(path)
    assert os.path.isfile(js)
    assert sorted(os.listdir(tmp_path)) == ["tiny-test.synthesis.json", "tiny-test.yaml"]  # nothing else written
    preset = load_gains(path)
    assert LoopGains.from_preset(preset) == best.gains
    assert preset.system == "nominal"
    assert "certificate" in preset.certificate
    assert "h = 0.8/0.79" in preset.certificate


def test_global_stage_tries_the_stiffest_damped_set_first():
    """With the gravity-mismatch input the global certificate needs a stiff position spring as well as
    heavy damping: of two equally damped sets, the faster one (f21 = -3, abscissa -0.20) has no global
    uncertain certificate and the stiffer one (f21 = -10, abscissa -0.06) has; with n_global = 1 (the
    heaviest set plus the best-ranked one get a global try), synthesis must try the stiffer set and rank
    it first."""
    fast, stiff = LoopGains.symmetric(-3, -200, -0.1, -0.3), LoopGains.symmetric(-10, -200, -0.1, -0.3)
    res = synthesize(candidates=[fast, stiff], uncertain=True, n_global=1, n_confirm=1, simulate_duration=0.0,
                     confirm_grid=2)
    tried = {c.gains.label(): c.global_ for c in res.ranked + res.unconfirmed}
    assert tried[fast.label()].get("verdict") != "certified"   # tried as the best-ranked set, or not at all
    assert tried[stiff.label()].get("verdict") == "certified", tried[stiff.label()]
    assert "gravity" in " ".join(tried[stiff.label()]["assumptions"]).lower()
    assert res.best().gains == stiff
    assert res.best().strength == "global"


def test_spectrum_stage_on_processes_equals_the_sequential_one():
    """bound_abscissae on two processes returns the sequential abscissae, in order (16 candidates: the
    smallest batch that is spread over processes)."""
    from teleop_drake.stability.synthesis import bound_abscissae
    from teleop_drake.stability.uncertainty import DelayBounds, default_uncertainty

    cands = candidate_grid()[::15]
    assert len(cands) == 16
    delays, unc = DelayBounds(), default_uncertainty()
    sequential = bound_abscissae(cands, delays, False, unc, workers=1)
    assert bound_abscissae(cands, delays, False, unc, workers=2) == sequential
    assert any(a < 0 for a in sequential)   # the sample holds stable sets ...
    assert any(a > 0 for a in sequential)   # ... and unstable ones


def _children(pid: int) -> list:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(c) for c in f.read().split()]
    except OSError:
        return []


def _running(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/status") as f:
            return "zombie" not in f.read()
    except OSError:
        return False


def test_ctrl_c_during_the_spectrum_stage_stops_the_workers(tmp_path):
    """Ctrl-C while the spectrum stage runs on worker processes (the command line uses the CPU count,
    2 here): the command answers "interrupted" (exit 130) and leaves no worker behind (the queued
    spectra are dropped, not awaited)."""
    import signal
    import subprocess
    import sys
    import time

    proc = subprocess.Popen([sys.executable, "-m", "teleop_drake.cli", "stability", "synthesize", "--system",
                             "uncertain", "--out", str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        deadline = time.monotonic() + 180
        while len(_children(proc.pid)) < 2 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
        workers = _children(proc.pid)
        assert len(workers) >= 2, "the spectrum stage never started its workers"
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "interrupted" in err
    assert "Traceback" not in err
    time.sleep(1.0)
    assert [w for w in workers if _running(w)] == []
    assert os.listdir(tmp_path) == []        # nothing saved: the search did not finish


def test_grid_validation():
    with pytest.raises(ValueError, match="grid.damping"):
        candidate_grid({"position": (-1,), "damping": (), "coupling": (-1,), "integral": (-1,)})


def test_alternating_refinement_never_lowers_the_margin():
    """docs/theory.md §7: each step's solution is feasible for the next, so the re-verified margin of the
    global certificate does not decrease, and the gains leave the symmetric grid (local != remote)."""
    from teleop_drake.stability.synthesis import refine_alternating

    start = LoopGains.symmetric(-3, -200, -0.1, -0.3)
    hist = refine_alternating(start, iterations=2)
    margins = [m for _, m in hist]
    assert len(margins) >= 2
    assert all(b >= a * (1 - 1e-6) for a, b in zip(margins, margins[1:]))  # iteration order
    assert margins[-1] > margins[0]
    best = max(hist, key=lambda h: h[1])[0]
    assert best.local != best.remote


def test_loop_gains_diagonal_presets_and_refusals():
    """docs/theory.md §3.1: per-joint gains from a preset (diagonal lists), equal entries stored as scalars,
    full matrices and mixed lengths refused with the field named."""
    from teleop_drake.gains import GainPreset, SideGains
    from teleop_drake.stability.synthesis import gains_preset

    side = SideGains(position=[-3.0], damping=[-200.0, -150.0], coupling=[-0.05, -0.05], integral=[-0.3])
    g = LoopGains.from_preset(GainPreset(local=side, remote=side), 2)
    assert g.local == (-3.0, (-200.0, -150.0), -0.05, -0.3)
    assert not g.is_scalar
    assert g.n_joints == 2
    assert np.allclose(g.matrix("local", 1, 2), np.diag([-200.0, -150.0]))
    assert g.joint(1).local == (-3.0, -150.0, -0.05, -0.3)
    assert LoopGains.from_vector(g.vector(2), 2) == g
    assert LoopGains.from_preset(gains_preset(g, "x", "", ""), 2) == g  # round trip through a preset
    full = SideGains(position=[-3.0], damping=[-200.0, 1.0, 1.0, -150.0], coupling=[-0.05], integral=[-0.3])
    with pytest.raises(ValueError, match="gains.local.damping"):
        LoopGains.from_preset(GainPreset(local=full, remote=side), 2)
    with pytest.raises(ValueError, match="same length"):
        LoopGains((-3.0, (-200.0, -150.0), -0.05, -0.3), (-3.0, (-2.0, -1.0, -4.0), -0.05, -0.3))
    with pytest.raises(ValueError, match="gains.remote.integral"):
        LoopGains((-3.0, -200.0, -0.05, -0.3), (-3.0, -200.0, -0.05, (0.0, -0.3)))


def test_diagonal_refinement_never_lowers_the_margin():
    """docs/theory.md §7: the alternating iteration over the 2 x 8 per-joint, per-side gains (diagonal-gain
    certificate of docs/theory.md §3.1, here on a narrow inertia range and a coarse polygon to stay fast) keeps
    the re-verified margin non-decreasing and leaves the scalar gains (the joints' gains differ)."""
    import dataclasses

    from teleop_drake.stability.synthesis import refine_alternating
    from teleop_drake.stability.uncertainty import default_uncertainty

    unc = dataclasses.replace(default_uncertainty(), theta_nominal=(300.0, 600.0))
    start = LoopGains.symmetric(-3, -200, -0.1, -0.3)
    hist = refine_alternating(start, unc=unc, iterations=2, structure="diagonal", n_poly=4)
    margins = [m for _, m in hist]
    assert len(margins) >= 2
    assert all(b >= a * (1 - 1e-6) for a, b in zip(margins, margins[1:]))
    assert margins[-1] > margins[0]
    best = max(hist, key=lambda h: h[1])[0]
    assert not best.is_scalar
    with pytest.raises(ValueError, match="gain_structure"):
        refine_alternating(start, unc=unc, iterations=1, structure="full")


def test_cli_gain_structure_bad_value_is_one_line(capsys, tmp_path):
    from teleop_drake.cli import main

    rc = main(["stability", "synthesize", "--refine", "1", "--gain-structure", "full", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert "--gain-structure" in err
    assert len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()  # refused before anything is written


def test_cli_check_takes_a_diagonal_preset(tmp_path, capsys):
    """A per-joint preset passes through `stability check`: spectrum of the 2-joint loop (docs/theory.md §3.1),
    Theorem 1 as printed and the frozen strength reported as not available instead of failing."""
    from teleop_drake.cli import main

    path = tmp_path / "diag.yaml"
    path.write_text("name: diag\ndescription: test\n"
                    "local: {position: [-3.0], damping: [-200.0, -150.0], coupling: [-0.05], integral: [-0.3]}\n"
                    "remote: {position: [-3.0], damping: [-200.0, -150.0], coupling: [-0.05], integral: [-0.3]}\n"
                    "certificate: ''\nsystem: nominal\n")
    rc = main(["stability", "check", "--gains", str(path), "--method", "spectrum"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "[-200 -150]" in out
    assert "diagonal gains" in out
    rc = main(["stability", "check", "--gains", str(path), "--method", "theorem1"])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert "--method" in err
