"""The comparison over channels (docs/network.md §5): its metrics on real runs and its winner rule."""

import math

import numpy as np

from teleop_drake.study.channels import ChannelPlan, report_markdown, run_case, summarize, winners


def test_wave_variables_put_no_energy_into_the_arms_and_ida_pbc_does():
    """The wave channel is passive (docs/network.md (W4)–(W7)): the energy its controllers give the arms
    never rises above zero; IDA-PBC's position terms do give energy (its certificate is not a passivity one)."""
    wave = run_case(("wave", "scenario1", "bursty", 0), 1.0)
    ida = run_case(("ida-pbc", "scenario1", "continuous", 0), 1.0)
    assert wave["generated_energy"] <= 1e-9
    assert ida["generated_energy"] > 1e-4
    for record in (wave, ida):
        assert record["position_rms"] > 0 and math.isfinite(record["force_rms"])
        assert record["drift"] <= np.sqrt(2) * 2 * np.pi


def test_the_winner_is_the_smallest_median_among_controllers_that_never_diverged():
    rows = [{"scenario": "s", "channel": "c", "controller": name, "runs": 2, "diverged": d,
             "position_rms": e, "force_rms": 1.0, "generated_energy": 0.0, "drift": e}
            for name, d, e in (("a", 0, 0.3), ("b", 1, 0.1), ("c", 0, 0.2))]
    found = {m: (c, v) for _, _, m, c, v in winners(rows)}
    assert found["position_rms"] == ("c", 0.2)
    text = report_markdown(ChannelPlan(controllers=("a", "b", "c"), scenarios=("s",), channels=("c",)), rows)
    assert "**c** (0.2)" in text and "| s | c | b | 1/2 |" in text
    records = [{"scenario": "s", "channel": "c", "controller": "a", "verdict": v, "position_rms": x,
                "force_rms": x, "generated_energy": x, "drift": x} for v, x in (("bounded", 1.0), ("diverged", 3.0))]
    (row,) = summarize(records)
    assert row["diverged"] == 1 and row["position_rms"] == 2.0
