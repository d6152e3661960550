"""The Newton-matrix refresh of the implicit integrators (teleop_drake/refresh.py)."""

import copy

import numpy as np

from teleop_drake.config import load_config
from teleop_drake.refresh import EVERY
from teleop_drake.simulate import simulate


def _draw(duration):
    """The Monte Carlo draw whose steps collapsed at max step 0.3 s without the refresh (docs/numerics.md)."""
    config = load_config("scenario2")
    config.gains = "certified-uncertain-rigorous"
    config.simulation.seed = 1026
    config.simulation.duration = duration
    config.simulation.simulator.max_step_size = 0.3
    config.simulation.simulator.accuracy = 1e-4
    return config


def test_the_collapsing_draw_keeps_its_steps():
    """Without fresh matrices this draw shrank its steps to 2e-5 s on a smooth solution from
    t ≈ 1.34 s on (≈ 19 000 steps by t = 2.5 s); with them it advances 4 s in a few dozen steps."""
    result = simulate(_draw(4.0))
    assert result.metrics["status"] == "complete"
    assert result.stats["steps"] < 200


def test_refresh_counts_and_settings_survive():
    """Across the refreshes the step count is the whole run's (every step is logged), a refresh
    happens every EVERY steps, and the integrator keeps its max step (no step exceeds it)."""
    result = simulate(_draw(30.0))
    steps = result.stats["steps"]
    assert steps == len(result.t) - 1
    assert result.stats["matrix_refreshes"] == steps // EVERY
    assert np.max(np.diff(result.t)) <= 0.3 + 1e-12


def test_an_explicit_scheme_is_not_refreshed():
    """runge_kutta3 has no Newton matrices: nothing is reset."""
    config = copy.deepcopy(_draw(3.0))
    config.simulation.simulator.integration_scheme = "runge_kutta3"
    result = simulate(config)
    assert result.stats["matrix_refreshes"] == 0
