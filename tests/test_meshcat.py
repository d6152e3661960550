"""The 3-D view: geometry in the model files, both arms and the ghost in Meshcat, replay pages in Chromium."""

import time

import numpy as np
import pytest
from pydrake.geometry import Role, SceneGraph
from pydrake.systems.analysis import Simulator

import browser
from teleop_drake.arm import ArmConfig, make_arm_plant
from teleop_drake.cli import main
from teleop_drake.config import load_config
from teleop_drake.station import make_teleop_station, set_initial_conditions
from teleop_drake.visualization import DRAWN, VIEW_OFFSETS, start_meshcat

THREE_LINK = "teleop_drake/models/three_link_arm.urdf"


@pytest.fixture(scope="module")
def meshcat():
    return start_meshcat()


@pytest.mark.parametrize("arm,bodies_drawn", [(ArmConfig(), {"base", "link1", "link2"}),
                                              (ArmConfig(model_file=THREE_LINK), {"base", "link1", "link2", "link3", "tip"})])
def test_model_files_have_visual_geometry_and_tip_collision(arm, bodies_drawn):
    scene_graph = SceneGraph()
    plant = make_arm_plant(arm, scene_graph=scene_graph)
    inspector = scene_graph.model_inspector()
    drawn = {plant.GetBodyFromFrameId(inspector.GetFrameId(g)).name()
             for g in inspector.GetAllGeometryIds(Role.kIllustration)}
    assert drawn == bodies_drawn
    touching = {plant.GetBodyFromFrameId(inspector.GetFrameId(g)).name()
                for g in inspector.GetAllGeometryIds(Role.kProximity)}
    tip_body = plant.GetFrameByName(arm.tip_frame).body().name()
    assert tip_body in touching


def test_geometry_leaves_the_dynamics_unchanged():
    """Registering the model's geometry with a SceneGraph changes neither M(q) nor g(q) (point masses of Table I)."""
    bare = make_arm_plant()
    drawn = make_arm_plant(scene_graph=SceneGraph())
    q = np.array([0.3, -0.8])
    contexts = [p.CreateDefaultContext() for p in (bare, drawn)]
    for p, c in zip((bare, drawn), contexts):
        p.SetPositions(c, q)
    np.testing.assert_array_equal(bare.CalcMassMatrix(contexts[0]), drawn.CalcMassMatrix(contexts[1]))
    np.testing.assert_array_equal(bare.CalcGravityGeneralizedForces(contexts[0]),
                                  drawn.CalcGravityGeneralizedForces(contexts[1]))


def test_without_a_view_the_station_has_no_scene_graph():
    """The default simulation stays standalone plants (fast path): no SceneGraph unless a view or contact asks."""
    diagram, systems = make_teleop_station(load_config("scenario2"))
    assert not any(isinstance(s, SceneGraph) for s in diagram.GetSystems())
    assert systems.view is None


def test_view_draws_both_arms_side_by_side_and_the_ghost_at_the_delayed_local_pose(meshcat):
    """The scene tree holds local, remote and ghost; the ghost's tip sits where q_l(t − T_l) puts it."""
    config = load_config("scenario2")
    config.simulation.duration = 3.0
    diagram, systems = make_teleop_station(config, meshcat=meshcat)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    set_initial_conditions(diagram, context, systems, config)
    simulator.AdvanceTo(3.0)
    for path in systems.view.paths().values():
        assert meshcat.HasPath(path), path
    # the ghost's tip from the view's pose output, against q_l(t − T_l) from the station's own signals
    view = systems.view
    ghost = view.plants["ghost"]
    pose_system = diagram.GetSubsystemByName("ghost_view_offset")
    poses = pose_system.get_output_port().Eval(pose_system.GetMyContextFromRoot(context))
    link2 = ghost.GetBodyByName("link2")
    frame_id = ghost.GetBodyFrameIdOrThrow(link2.index())
    delayed = systems.delays["forward"].GetOutputPort("delayed").Eval(
        systems.delays["forward"].GetMyContextFromRoot(context))
    q_l = systems.plants["local"].GetPositions(systems.plants["local"].GetMyContextFromRoot(context))
    assert np.max(np.abs(delayed - q_l)) > 1e-3  # the arm moved: the ghost lags it
    c = ghost.CreateDefaultContext()
    ghost.SetPositions(c, delayed)
    expected = ghost.EvalBodyPoseInWorld(c, link2).translation() + VIEW_OFFSETS[DRAWN["ghost"][0]]
    np.testing.assert_allclose(poses.value(frame_id).translation(), expected, atol=1e-12)
    remote_base = VIEW_OFFSETS["remote"] - VIEW_OFFSETS["local"]
    assert remote_base[0] > 2 * (config.arm.l1 + config.arm.l2)  # side by side, never overlapping


def test_replay_page_draws_both_arms_in_chromium(tmp_path):
    """simulate --replay writes a self-contained replay.html; Chromium draws the blue local and orange remote arm."""
    out = tmp_path / "run"
    assert main(["simulate", "--scenario", "wall", "--duration", "2", "--replay", "--quiet", "--out", str(out)]) == 0
    page = out / "replay.html"
    html = page.read_text()
    assert 'src="http' not in html  # self-contained: scripts and scene are inlined
    with browser.Page(f"file://{page}") as tab:
        tab.wait_for("document.querySelectorAll('li.title').length > 5", timeout=120)
        time.sleep(2.0)   # the first frames drawn
        titles = tab.evaluate("Array.from(document.querySelectorAll('li.title')).map(e => e.textContent)")
        # the legend's colour swatches would count as arm pixels: hide the page's own boxes
        tab.evaluate("['teleop-legend', 'teleop-readout'].forEach(id => document.getElementById(id).remove())")
        image = tab.screenshot(str(tmp_path / "replay.png"))
    assert {"teleop", "local", "remote", "ghost", "table_visual", "Animations"} <= set(titles), sorted(set(titles))
    counts = browser.counts_by_half(image)
    assert counts["local_blue"] > 50, counts
    assert counts["remote_orange"] > 50, counts
    assert counts["orange_left"] < 5, counts  # the local arm is not orange: the colours tell them apart


def test_three_dof_urdf_arm_is_drawn_with_a_table(meshcat, tmp_path):
    """Any URDF arm gets the same view: the 3-DOF example over a table, replayed to a page."""
    from teleop_drake.forces import ForceConfig
    from teleop_drake.simulate import replay_run

    config = load_config("wall")
    config.arm.model_file = THREE_LINK
    config.initial.q_l, config.initial.v_l = [0.0, 0.2, -0.3], [0.0, 0.0, 0.0]
    config.initial.q_r, config.initial.v_r = [0.1, 0.3, -0.2], [0.0, 0.0, 0.0]
    config.human = ForceConfig(times=[0.0], values=[[0.0, 0.0, 0.0]])
    config.environment.times, config.environment.values = [0.0], [[0.0, 0.0, 0.0]]
    config.environment.contact.top = -0.05
    config.simulation.duration = 0.5
    result, size = replay_run(config, str(tmp_path / "replay.html"), meshcat)
    assert result.q_r.shape[1] == 3
    assert size > 100_000
    for name in ("local", "remote", "ghost"):
        assert meshcat.HasPath(f"/drake/teleop/{name}/three_link_arm"), name


def test_realtime_without_a_view_is_a_one_line_error(capsys):
    assert main(["simulate", "--realtime", "--duration", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "--realtime" in err


def test_one_meshcat_serves_successive_stations(meshcat):
    config = load_config("wall")
    for _ in range(2):
        diagram, systems = make_teleop_station(config, meshcat=meshcat)
        assert systems.view.readout is not None
    assert {"T_l (s)", "T_r (s)"} <= set(meshcat.GetSliderNames())


def test_simulate_meshcat_keeps_serving_until_enter(tmp_path):
    """simulate --meshcat from a terminal: after the run the page stays served (its port still accepts)
    until Enter is pressed; then the command exits 0."""
    import os
    import pty
    import socket
    import subprocess
    import sys
    import time

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    controller, terminal = pty.openpty()
    process = subprocess.Popen([sys.executable, "-m", "teleop_drake.cli", "simulate", "--duration", "0.5", "--quiet",
                                "--meshcat", "--out", str(tmp_path / "run")], cwd=root, stdin=terminal,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                               env={**os.environ, "PYTHONPATH": root})
    os.close(terminal)
    try:
        lines = []
        while not any("press Enter" in line for line in lines):
            line = process.stdout.readline()
            assert line, "".join(lines)
            lines.append(line)
        url = next(line.split()[1] for line in lines if line.startswith("Meshcat:"))
        port = int(url.rsplit(":", 1)[1].strip("/"))
        time.sleep(6.0)            # longer than the ≈ 5 s a finished run used to keep the server
        with socket.socket() as s:
            assert s.connect_ex(("localhost", port)) == 0, "the server closed before Enter"
        assert process.poll() is None
        os.write(controller, b"\n")
        assert process.wait(timeout=60) == 0
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        os.close(controller)


def test_replay_page_shows_the_legend_and_the_recorded_readouts(tmp_path):
    """The replay page (Chromium over the DevTools protocol) carries a legend of the colours and a
    read-out box that follows the animation: the T_l it shows at time t is the logged T_l(t)."""
    import re

    out = tmp_path / "run"
    assert main(["simulate", "--scenario", "wall", "--duration", "2", "--replay", "--quiet", "--out", str(out)]) == 0
    with browser.Page(f"file://{out / 'replay.html'}") as page:
        text = page.wait_for("(() => { const t = document.getElementById('teleop-readout').textContent;"
                             " return t.includes('T_l') && !t.startsWith('t = 0.00') ? t : ''; })()", timeout=120)
        legend = page.evaluate("document.getElementById('teleop-legend').textContent")
    assert "remote arm" in legend
    assert "q_l(t − T_l)" in legend
    t = float(re.search(r"t = ([0-9.]+) s", text).group(1))
    shown = float(re.search(r"T_l \(s\) = ([0-9.]+)", text).group(1))
    data = np.load(out / "trajectory.npz")
    assert shown == pytest.approx(np.interp(t, data["t"], data["T_l"]), abs=2e-3), (text, t)


def test_a_study_replay_page_leaves_the_run_as_it_is(tmp_path):
    """A Table III task with a replay page (drawn from the log afterwards) takes the same steps and
    gives the same metrics, to the bit, as the same task without one; the page has the three arms
    and the read-outs of the log."""
    from teleop_drake.study.runner import Task, run_task

    config = load_config("scenario2")
    config.simulation.duration = 3.0
    page = tmp_path / "replay.html"
    with_page, without = run_task(Task("a", config, replay=str(page))), run_task(Task("a", config))
    assert with_page["ok"] and without["ok"], with_page["error"] + without["error"]
    assert with_page["stats"]["steps"] == without["stats"]["steps"]
    keys = ("mse", "max_abs_error", "final_abs_error", "verdict")
    assert {k: with_page["metrics"][k] for k in keys} == {k: without["metrics"][k] for k in keys}
    assert with_page["replay"]["bytes"] == len(page.read_bytes()) > 100_000
    html = page.read_text()
    assert "teleop-readout" in html and "T_l (s)" in html
