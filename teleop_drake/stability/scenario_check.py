"""The certificate of a run as configured, in the form asked for: forces by amplitude (docs/theory.md
§8.2, :mod:`.amplitude_form`) or by rate (§8, :mod:`.scenario`)."""

from __future__ import annotations

from teleop_drake.errors import ConfigError

from .model import LoopGains
from .uncertainty import DelayBounds
from .scenario import ScenarioVerdict, check_rate_scenario


def check_scenario(cfg, gains: LoopGains, uncertain: bool, delays: DelayBounds | None = None,
                   v_grid=None, gravity: bool = True, log=None, cross_check: bool = True,
                   form: str = "rate") -> ScenarioVerdict:
    """Is the run as configured covered?  ``form`` "amplitude": every force with |τ0(t)| <= F
    (:func:`.amplitude_form.check_amplitude`, docs/theory.md §8.2); "rate": the configured τ0 tables'
    rates as inputs (:func:`.scenario.check_rate_scenario`, §8).  ``delays``: default the config's
    bounds; ``v_grid``: the speeds v_max searched; ``cross_check``: the level solved by both solvers."""
    from .amplitude_form import check_amplitude
    from .dissipativity import FORMS

    if form not in FORMS:
        raise ConfigError("--force-form", f"must be one of {', '.join(FORMS)}, got {form!r}")
    if not gains.is_scalar:
        raise ConfigError("gains", "the scenario certificate takes scalar-times-identity gains")
    delays = delays or DelayBounds(cfg.forward_delay.h, cfg.backward_delay.h, cfg.forward_delay.mu,
                                   cfg.backward_delay.mu)
    if form == "amplitude":
        return check_amplitude(cfg, gains, uncertain, delays, v_grid, gravity, log, cross_check)
    return check_rate_scenario(cfg, gains, uncertain, delays, v_grid, gravity, log, cross_check)
