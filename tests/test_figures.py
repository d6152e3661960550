"""Figures laid out for a page: sizes, shared axes, marks for divergence, payload and faults, clipped
start transients, titles and legends (the figure objects are inspected before they are saved)."""

import numpy as np
import pytest

from teleop_drake import plots
from teleop_drake.config import load_config
from teleop_drake.simulate import TRAJECTORY_KEYS, SimResult


@pytest.fixture
def captured(monkeypatch):
    """The figures the plotting functions would save (they are closed after the test)."""
    import matplotlib.pyplot as plt

    figures = []

    def keep(fig, path, formats=("png", "svg")):
        figures.append(fig)
        return [path]

    monkeypatch.setattr(plots, "save_figure", keep)
    yield figures
    for fig in figures:
        plt.close(fig)


def run(t_end=20.0, scale=0.05, spike=0.0, diverge=False, n=2):
    """A synthetic run: small smooth motions; ``spike`` a start transient of the velocities (first 0.1 s);
    ``diverge``: positions grow to 5 rad (it ends at t_end)."""
    t = np.linspace(0.0, t_end, 400)
    base = scale * np.sin(t)[:, None] * np.ones((1, n))
    q_l, q_r = base.copy(), 0.9 * base
    if diverge:
        q_r = q_r + 5.0 * (t / t_end)[:, None] ** 8
    v = np.gradient(base, t, axis=0)
    v[t < 0.1] += spike
    tau = np.ones((len(t), n)) * 0.1
    return {"t": t, "q_l": q_l, "q_r": q_r, "v_l": v, "v_r": 0.9 * v, "tau_l": tau, "tau_r": tau,
            "tau_h": np.zeros((len(t), n)), "tau_e": np.zeros((len(t), n)), "T_l": 0.5 + 0 * t, "T_r": 0.5 + 0 * t}


def texts(fig) -> list:
    return [t.get_text() for ax in fig.axes for t in ax.texts] + [t.get_text() for t in fig.texts]


def test_several_runs_fill_a_two_column_page_with_shared_axes(captured):
    plots.plot_positions([run(), run(scale=0.1), run()], ["a", "b", "c"], "x.png", title="T")
    fig = captured[0]
    assert fig.get_size_inches()[0] == pytest.approx(plots.TWO_COLUMNS)
    axes = np.array(fig.axes).reshape(3, 3)
    for row in axes:
        assert len({ax.get_ylim() for ax in row}) == 1     # one y range per row
    assert len({ax.get_xlim() for ax in axes.ravel()}) == 1  # one time axis


def test_one_run_fits_one_column(captured):
    plots.plot_velocities([run()], ["a"], "x.png", title="T")
    assert captured[0].get_size_inches()[0] == pytest.approx(plots.ONE_COLUMN)


def test_a_diverged_run_is_marked_and_does_not_set_the_shared_scale(captured):
    marks = [plots.Marks(), plots.Marks(diverged_at=3.8)]
    plots.plot_positions([run(), run(t_end=3.8, diverge=True)], ["ok", "diverged"], "x.png", marks=marks)
    fig = captured[0]
    axes = np.array(fig.axes).reshape(3, 2)
    assert axes[0, 1].get_ylim()[1] < 1.0                   # the 5 rad blow-up is off the shared scale
    crosses = [line for line in axes[0, 1].lines if line.get_marker() == "x"]
    assert crosses
    assert crosses[0].get_xdata()[0] == pytest.approx(3.8)
    assert axes[0, 1].get_title().endswith("\ndiverged at 3.8 s")   # several runs: in the column's head


def test_an_event_line_marks_when_the_payload_goes_on(captured):
    marks = [plots.Marks(events=[(10.0, "payload on")])]
    plots.plot_velocities([run()], ["a"], "x.png", marks=marks)
    fig = captured[0]
    for ax in fig.axes:
        assert any(np.allclose(line.get_xdata(), 10.0) for line in ax.lines), "no line at t = 10 s"
    assert "payload on" in [t.get_text() for t in fig.axes[0].texts]


def test_a_start_spike_is_left_off_scale_and_its_extent_written(captured):
    plots.plot_velocities([run(spike=-2.5)], ["a"], "x.png")
    ax = captured[0].axes[0]
    low, high = ax.get_ylim()
    assert low > -0.5                                       # the later motion (≈ 0.05 rad/s) is readable
    notes = [t.get_text() for t in ax.texts]
    assert any("start off-scale" in s and "-2.5" in s for s in notes), notes


def test_without_a_spike_nothing_is_clipped(captured):
    plots.plot_velocities([run()], ["a"], "x.png")
    assert not any("off-scale" in s for s in texts(captured[0]))


def test_the_error_panel_defines_e_k_and_the_legend_names_every_line(captured):
    plots.plot_positions([run()], ["a"], "x.png")
    fig = captured[0]
    assert "q_{kl} - q_{kr}" in fig.axes[-1].get_ylabel()
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert legend == ["local $q_{kl}$", "remote $q_{kr}$", "$e_1$", "$e_2$"]


def test_plot_run_titles_name_scenario_seed_and_controller(captured):
    config = load_config("scenario2")
    config.simulation.seed = 7
    a = run()
    result = SimResult(config=config, metrics={}, true_masses={}, stats={}, **{k: a[k] for k in TRAJECTORY_KEYS})
    plots.plot_run(result, "out", label="IDA-PBC (certified-robust)", titles=True)
    titles = [fig._suptitle.get_text().replace("\n", " ") for fig in captured if fig._suptitle is not None]
    titles += [fig.axes[0].get_title().replace("\n", " ") for fig in captured]
    assert any("scenario2, seed 7: IDA-PBC (certified-robust)" in t for t in titles), titles


def test_hardware_positions_mark_the_fault_where_the_log_ends(captured):
    from teleop_drake.hardware.diagram import plot_hardware

    a = run(t_end=1.8)
    result = SimResult(config=load_config("scenario2"), metrics={"fault": "remote arm: no sample for 301 ms"},
                       true_masses={}, stats={}, **{k: a[k] for k in TRAJECTORY_KEYS})
    plot_hardware(result, "out")
    positions = captured[0]
    assert any(np.allclose(line.get_xdata(), 1.8) for line in positions.axes[0].lines)
    assert any(s.startswith("fault: remote arm: no sample") for s in texts(positions)), texts(positions)


def test_study_marks_divergence_and_payload_onset_from_the_records():
    from teleop_drake.study.figures import run_marks

    a = run()
    a["tau_e"][a["t"] >= 10.0] = 0.01
    marks = run_marks({"arrays": a, "metrics": {"diverged": True, "end_time": 3.75}}, payload=True)
    assert marks.diverged_at == 3.75
    assert marks.events[0][1] == "payload on"
    assert marks.events[0][0] == pytest.approx(a["t"][a["t"] >= 10.0][0])


def test_monte_carlo_legend_lists_only_the_verdicts_that_occur(captured):
    from teleop_drake.study.montecarlo import plot_monte_carlo

    records = [{"label": "A", "seed": s, "ok": True,
                "metrics": {"mse": [1e-3, 1e-4], "max_abs_error": [0.1, 0.01], "verdict": "converged"}}
               for s in range(3)]
    plot_monte_carlo(records, "mc.png")
    legend = [t.get_text() for t in captured[0].legends[0].get_texts()]
    assert "converged" in legend
    assert "bounded" not in legend
    assert "diverged" not in legend


def test_replay_pages_are_named_after_the_preset(tmp_path):
    from teleop_drake.study.plan import Plan, gain_sets, table3_tasks

    tasks = table3_tasks(Plan.make(quick=True), gain_sets(["certified-robust"]), str(tmp_path))
    pages = {t.replay.rsplit("/", 1)[1] for t in tasks}
    assert "table3_scenario2_certified-robust.html" in pages
    assert "table3_scenario2_certified.html" not in pages
