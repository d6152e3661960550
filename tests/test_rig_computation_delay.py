"""The default gains' computation-delay cliff (docs/rig.md, "The computation delay's cliff"): the exact
sampled radius of the held loop and rig-mode ``simulate`` agree on which side of it a delay is."""

import pytest

from teleop_drake.config import load_config
from teleop_drake.gains import load_gains
from teleop_drake.stability.model import LoopGains
from teleop_drake.stability.rig_synthesis import rig_run
from teleop_drake.stability.sampled import exact_radius
from teleop_drake.stability.uncertainty import compute_uncertainty


def _nominal_radius(gains, t_c):
    unc = compute_uncertainty(load_config("scenario2").arm)
    return max(exact_radius(gains, t, t, 0.005, t_c, 0, 0) for t in unc.theta_range(False))


@pytest.mark.parametrize("t_c, rings", [(0.0025, False), (0.0045, True)])
def test_rig_mode_rings_at_tau_max_exactly_past_the_exact_radius(t_c, rings):
    """t_c = 2.5 ms: the damping mode inside the unit circle (the radius is the slow mode's 0.999) and rig
    mode within 1 % at tau_max; 4.5 ms: radius > 1 at the nominal masses and the remote arm at tau_max
    in more than 5 % of the periods after the ramp (scenario 2, default gains, seed 0, 6 s)."""
    cfg = load_config("scenario2")
    gains = LoopGains.from_preset(load_gains(cfg.gains))
    radius = _nominal_radius(gains, t_c)
    cfg.rig.computation_delay = t_c
    r = rig_run(cfg, gains, 6.0)
    assert r["failure"] == ""
    if rings:
        assert radius > 1.05 and r["saturated_fraction"][1] > 0.05
    else:
        assert radius < 1.0 and max(r["saturated_fraction"]) < 0.01
