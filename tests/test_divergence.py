"""Early divergence detection against synthetic signals with known growth, and on the paper's gains."""

import math

import numpy as np

from teleop_drake.config import load_config
from teleop_drake.divergence import DivergenceMonitor
from teleop_drake.metrics import diverged_reason
from teleop_drake.simulate import simulate

N = 2
Q_BOUND, V_BOUND = 2 * math.pi, 50.0


def feed(monitor, times, speed):
    """Run the monitor over q = 0, q̇ = [speed(t), 0] on both arms; returns (t, reason) of the first stop."""
    for t in times:
        x = np.array([0.0, 0.0, speed(t), 0.0])
        reason = monitor.check(t, x, x)
        if reason:
            return t, reason
    return None, ""


def test_growing_oscillation_is_stopped_before_the_velocity_bound():
    """q̇ = 0.5 e^{2t} sin(60 t) (growth rate 2 s⁻¹, as errata §7's roots) reaches v_bound at t ≈ 2.3 s;
    the monitor stops it once the peak passes v_bound/10 = 5 rad/s (t ≈ 1.15 s) and says why."""
    monitor = DivergenceMonitor(N, Q_BOUND, V_BOUND)
    t, reason = feed(monitor, np.arange(0, 5, 1e-3), lambda t: 0.5 * math.exp(2 * t) * math.sin(60 * t))
    assert t is not None
    assert 1.15 <= t < 2.0
    assert reason.startswith("|q̇| growing")


def test_large_but_steady_or_decaying_oscillations_run_on():
    """8 rad/s steady, or decaying from 20 rad/s: above the floor, but not growing, so never stopped."""
    for speed in (lambda t: 8.0 * math.sin(60 * t), lambda t: 20.0 * math.exp(-0.3 * t) * math.sin(60 * t)):
        monitor = DivergenceMonitor(N, Q_BOUND, V_BOUND)
        assert feed(monitor, np.arange(0, 10, 1e-3), speed) == (None, "")


def test_slow_growth_below_the_floor_is_left_to_the_bounds():
    """Growth that stays below v_bound/10 (here up to 4 rad/s) is not flagged."""
    monitor = DivergenceMonitor(N, Q_BOUND, V_BOUND)
    assert feed(monitor, np.arange(0, 3, 1e-3), lambda t: 0.2 * math.exp(t) * math.sin(60 * t)) == (None, "")


def test_hard_bounds_keep_the_project_definition():
    """|q| > q_bound, |q̇| > v_bound, NaN and ∞ (anywhere in the state) give exactly
    metrics.diverged_reason's text."""
    for x in (np.array([7.0, 0.0, 0.0, 0.0]), np.array([0.0, 0.0, 51.0, 0.0]), np.array([np.nan, 0.0, 0.0, 0.0]),
              np.array([0.0, 0.0, 0.0, np.nan]), np.array([0.0, 0.1, np.nan, 0.0]), np.array([0.0, np.inf, 0.0, 0.0])):
        monitor = DivergenceMonitor(N, Q_BOUND, V_BOUND)
        reason = monitor.check(0.1, x, np.zeros(4))
        assert reason == diverged_reason(x[:2], np.zeros(2), x[2:], np.zeros(2), Q_BOUND, V_BOUND)
        assert reason


def test_step_size_collapse_is_stopped():
    """2000 steps that advance less than 2000 x 1e-6 s end the run with the collapse reason."""
    monitor = DivergenceMonitor(N, Q_BOUND, V_BOUND)
    t, reason = feed(monitor, 1.0 + 1e-9 * np.arange(5000), lambda t: 0.1)
    assert t is not None
    assert reason.startswith("step size collapsed")
    steady = DivergenceMonitor(N, Q_BOUND, V_BOUND)
    assert feed(steady, 1e-3 * np.arange(5000), lambda t: 0.1) == (None, "")


def test_paper_gains_in_scenario_2_end_early_with_the_growth_reason():
    """Errata §7: Table II's gains blow up without passive forces; the run ends while |q̇| is still
    far below v_bound, flagged diverged with the growth reason."""
    config = load_config("scenario2")
    config.gains = "paper"
    config.simulation.duration = 20.0
    result = simulate(config)
    assert result.metrics["verdict"] == "diverged"
    assert result.metrics["diverged_reason"].startswith("|q̇| growing")
    assert np.max(np.abs(np.hstack([result.v_l, result.v_r]))) < V_BOUND / 2
