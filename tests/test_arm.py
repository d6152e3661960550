"""The arm MultibodyPlant against the closed-form 2-link model (independent oracle: tests/closed_form.py)."""

import numpy as np
import pytest

import closed_form as cf
from teleop_drake.arm import ArmConfig, make_arm_plant, massive_bodies, nominal_masses, scale_inertias, set_masses
from teleop_drake.errors import ConfigError
from teleop_drake.nominal import NominalModel

TABLE_I = dict(m1=0.11, m2=0.14, l1=0.2, l2=0.18)
THREE_LINK = "teleop_drake/models/three_link_arm.urdf"


@pytest.fixture(scope="module")
def model():
    return NominalModel(make_arm_plant(ArmConfig()))


def test_drake_M_Cv_g_match_closed_form_over_random_states(model):
    """M(q), C(q, q̇) q̇ and g(q) from Drake equal the closed form of Section 4 (docs/errata.md §1-2) to 1e-12."""
    rng = np.random.default_rng(0)
    for _ in range(200):
        q, v = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3, 3, 2)
        np.testing.assert_allclose(model.mass_matrix(q), cf.mass_matrix(q, **TABLE_I), atol=1e-14, rtol=1e-12)
        np.testing.assert_allclose(model.bias(q, v), cf.coriolis_christoffel(q, v, **TABLE_I) @ v, atol=1e-14, rtol=1e-12)
        np.testing.assert_allclose(model.gravity(q), cf.gravity(q, **TABLE_I), atol=1e-13, rtol=1e-12)


def test_mass_parameters_change_dynamics_like_the_closed_form():
    """Masses written into the context (the ±10 % draws) give the closed form with those masses."""
    plant = make_arm_plant()
    context = plant.CreateDefaultContext()
    set_masses(plant, context, [0.121, 0.126])
    q = np.array([0.4, -1.1])
    plant.SetPositions(context, q)
    np.testing.assert_allclose(plant.CalcMassMatrix(context),
                               cf.mass_matrix(q, 0.121, 0.126, 0.2, 0.18), rtol=1e-12)
    assert [b.name() for b in massive_bodies(plant)] == ["link1", "link2"]


def test_inertia_range_of_table_I_matches_errata_item_4(model):
    """The eigenvalue range of M(q) over q2 equals the closed form's, inside the paper's 0.0006 I < M < 0.031 I."""
    grid = np.linspace(0, 2 * np.pi, 721)
    eig = np.array([np.linalg.eigvalsh(model.mass_matrix([0.0, q2])) for q2 in grid])
    ref = np.array([np.linalg.eigvalsh(cf.mass_matrix([0.0, q2], **TABLE_I)) for q2 in grid])
    assert eig.min() == pytest.approx(ref.min(), rel=1e-9)
    assert eig.max() == pytest.approx(ref.max(), rel=1e-9)
    assert 0.0006 < eig.min() and eig.max() < 0.031


def test_other_urdf_arm_loads_through_the_same_path():
    plant = make_arm_plant(ArmConfig(model_file=THREE_LINK))
    assert plant.num_velocities() == 3 and plant.num_actuated_dofs() == 3
    assert plant.get_actuation_input_port().get_name() == "actuation"
    assert plant.get_state_output_port().get_name() == "state"


@pytest.mark.parametrize("field,kwargs,match", [
    ("arm.m1", dict(m1=-0.1), "positive"),
    ("arm.l2", dict(l2=0.0), "positive"),
    ("arm.mass_uncertainty", dict(mass_uncertainty=1.5), r"\[0, 1\)"),
    ("arm.model_file", dict(model_file="no/such/arm.urdf"), "no such file"),
    ("arm.tip_frame", dict(tip_frame="hand"), "no frame"),
])
def test_bad_arm_config_names_the_field(field, kwargs, match):
    with pytest.raises(ConfigError, match=match) as info:
        make_arm_plant(ArmConfig(**kwargs))
    assert info.value.field == field
    assert str(info.value).startswith(field)


# --- drawn masses as the plant's defaults -----------------------------------------------------

def _sdf_arm(tmp_path):
    """A 1-joint SDF pendulum with a distributed inertia (the SDF path of scale_inertias)."""
    path = tmp_path / "pendulum.sdf"
    path.write_text("""<?xml version="1.0"?>
<sdf version="1.7"><model name="pendulum">
  <link name="rod"><inertial><pose>0.1 0 0 0 0 0</pose><mass>0.2</mass>
    <inertia><ixx>1e-5</ixx><iyy>7e-4</iyy><izz>7e-4</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia>
  </inertial></link>
  <frame name="tip" attached_to="rod"><pose>0.2 0 0 0 0 0</pose></frame>
  <joint name="pivot" type="revolute"><parent>world</parent><child>rod</child>
    <axis><xyz>0 1 0</xyz></axis></joint>
</model></sdf>
""")
    return str(path)


@pytest.mark.parametrize("kind", ["builtin", "urdf", "sdf"])
def test_drawn_masses_as_defaults_equal_drakes_setmass(tmp_path, kind):
    """The plant built with ``masses`` has, in its default context, the mass matrix and gravity of
    the nominal plant after RigidBody.SetMass (Drake's own parameter path: centre of mass kept)."""
    arm = ArmConfig(model_file={"builtin": "", "urdf": THREE_LINK, "sdf": _sdf_arm(tmp_path)}[kind])
    nominal = make_arm_plant(arm)
    masses = nominal_masses(nominal) * np.linspace(0.91, 1.08, len(nominal_masses(nominal)))
    plant = make_arm_plant(arm, masses=masses)
    q = np.linspace(0.4, -0.9, plant.num_positions())
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    reference = nominal.CreateDefaultContext()
    set_masses(nominal, reference, masses)
    nominal.SetPositions(reference, q)
    np.testing.assert_allclose(plant.CalcMassMatrix(context), nominal.CalcMassMatrix(reference), rtol=1e-13, atol=1e-18)
    np.testing.assert_allclose(plant.CalcGravityGeneralizedForces(context),
                               nominal.CalcGravityGeneralizedForces(reference), rtol=1e-13, atol=1e-18)


def test_wrong_number_of_masses_is_named():
    with pytest.raises(ConfigError) as info:
        make_arm_plant(ArmConfig(), masses=[0.1])
    assert info.value.field == "masses"


def test_relative_mesh_paths_are_made_absolute_when_the_model_is_rewritten():
    text = ('<robot name="r"><link name="a"><inertial><mass value="1"/></inertial><visual><geometry>'
            '<mesh filename="meshes/a.obj"/></geometry></visual></link></robot>')
    out = scale_inertias(text, "urdf", {"a": 2.0}, "/models/r")
    assert 'filename="/models/r/meshes/a.obj"' in out


def test_built_in_arm_with_scaled_masses_is_the_text_scale_inertias_makes():
    """The built-in SDF rendered with mass scales is, as a parsed model, exactly the unscaled SDF
    rewritten by scale_inertias (the path every model file takes): the same masses to the bit."""
    from teleop_drake.arm import add_arm_model, render_two_link_sdf
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant
    arm = ArmConfig()
    scales = {"link1": 1.0731, "link2": 0.9137}
    masses = []
    for text in (render_two_link_sdf(arm, scales), scale_inertias(render_two_link_sdf(arm), "sdf", scales)):
        plant = MultibodyPlant(0.0)
        Parser(plant).AddModelsFromString(text, "sdf")
        plant.Finalize()
        masses.append(nominal_masses(plant))
    np.testing.assert_array_equal(masses[0], masses[1])
    assert masses[0][0] == float(arm.m1) * 1.0731 and masses[0][1] == float(arm.m2) * 0.9137
    with pytest.raises(ConfigError, match="masses"):      # a link the built-in arm does not have
        add_arm_model(MultibodyPlant(0.0), arm, scales={"elbow": 2.0})


@pytest.mark.parametrize("kind", ["builtin", "urdf"])
def test_cloned_arm_plant_is_the_parsed_plant_and_independent(kind):
    """arm_plant (a Clone of a cached prototype) has the parsed plant's ports, names, default masses
    and dynamics to the bit, and each call is its own plant: a default position set on one is not
    seen by the next; other masses are another prototype."""
    from teleop_drake.arm import arm_plant
    arm = ArmConfig(model_file={"builtin": "", "urdf": THREE_LINK}[kind])
    masses = nominal_masses(make_arm_plant(arm)) * 1.03
    parsed, first = make_arm_plant(arm, masses=masses), arm_plant(arm, masses)
    assert [first.get_input_port(i).get_name() for i in range(first.num_input_ports())] == \
        [parsed.get_input_port(i).get_name() for i in range(parsed.num_input_ports())]
    assert [b.name() for b in massive_bodies(first)] == [b.name() for b in massive_bodies(parsed)]
    np.testing.assert_array_equal(nominal_masses(first), nominal_masses(parsed))
    rng = np.random.default_rng(4)
    contexts = [p.CreateDefaultContext() for p in (parsed, first)]
    for _ in range(5):
        x = rng.uniform(-2, 2, 2 * parsed.num_positions())
        u = rng.uniform(-1, 1, parsed.num_actuated_dofs())
        derivatives = []
        for plant, context in zip((parsed, first), contexts):
            plant.SetPositionsAndVelocities(context, x)
            plant.get_actuation_input_port().FixValue(context, u)
            derivatives.append(plant.EvalTimeDerivatives(context).CopyToVector())
        np.testing.assert_array_equal(derivatives[0], derivatives[1])
    first.SetDefaultPositions(np.full(first.num_positions(), 0.7))
    second = arm_plant(arm, masses)
    assert second is not first
    np.testing.assert_array_equal(second.GetDefaultPositions(), parsed.GetDefaultPositions())
    np.testing.assert_array_equal(nominal_masses(arm_plant(arm, masses * 1.1)), nominal_masses(parsed) * 1.1)
