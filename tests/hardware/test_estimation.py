"""Eq. (54) complementary filter, docs/errata.md §13 joint coordinates, and the startup calibration."""

import math

import numpy as np
import pytest

from teleop_drake.hardware.estimation import (ACCEL_LSB_PER_G, GYRO_LSB_PER_RAD_S, ArmEstimator, Calibration,
                                              CalibrationError, ComplementaryFilter, absolute_to_joint,
                                              calibrate_static, joint_to_absolute, link_angles)


def imu_at_rest(q, mount_error=(0.0, 0.0), gyro_bias=(0.0, 0.0), omega=(0.0, 0.0)):
    """Ideal raw counts of the two IMUs (standard mounting) for joint pose q at rest."""
    theta, w = joint_to_absolute(np.asarray(q, float), np.asarray(omega, float))
    out = []
    for i in range(2):
        ang = theta[i] + mount_error[i]
        ax, ay = math.sin(ang), math.cos(ang)          # gravity reaction (0, 1 g) in the chip frame
        out.append((round(ax * ACCEL_LSB_PER_G), round(ay * ACCEL_LSB_PER_G),
                    round((w[i] + gyro_bias[i]) * GYRO_LSB_PER_RAD_S)))
    return out


def test_filter_limits_alpha_zero_and_one():
    acc = ComplementaryFilter(0.0)
    gyro = ComplementaryFilter(1.0)
    acc.update(0.0, 0.0, 0.0)
    gyro.update(0.0, 0.0, 0.0)
    for _ in range(100):
        a = acc.update(0.5, 1.0, 0.01)      # alpha = 0: the accelerometer solution
        g = gyro.update(0.5, 1.0, 0.01)     # alpha = 1: the gyro solution (pure integration)
    assert a == pytest.approx(0.5)
    assert g == pytest.approx(1.0)


def test_filter_is_eq54():
    f = ComplementaryFilter(0.9)
    f.update(0.2, 0.0, 0.0)
    q = f.update(0.3, 2.0, 0.005)
    assert q == pytest.approx(0.1 * 0.3 + 0.9 * (0.2 + 0.005 * 2.0))


def test_filter_removes_gyro_drift():
    """A gyro bias b gives a bounded error alpha T b / (1 - alpha), not a ramp."""
    alpha, dt, bias = 0.98, 0.002, 0.05
    f = ComplementaryFilter(alpha)
    for _ in range(20000):
        q = f.update(0.0, bias, dt)
    assert q == pytest.approx(alpha * dt * bias / (1 - alpha), rel=1e-6)
    assert abs(q) < 0.01


def test_filter_is_continuous_through_pi():
    f = ComplementaryFilter(0.9)
    f.update(math.pi - 0.01, 0.0, 0.0)
    qs = []
    for k in range(1, 200):
        true = math.pi - 0.01 + 0.001 * k
        measured = (true + math.pi) % (2 * math.pi) - math.pi      # atan2 wraps
        qs.append(f.update(measured, 0.5, 0.002))
    assert np.all(np.diff(qs) > 0)
    assert qs[-1] > math.pi


def test_errata13_absolute_to_joint_roundtrip():
    q, v = np.array([0.3, -1.1]), np.array([0.5, 2.0])
    theta, omega = joint_to_absolute(q, v)
    assert theta == pytest.approx([0.3, 0.3 - 1.1])
    assert omega == pytest.approx([0.5, 2.5])
    q2, v2 = absolute_to_joint(theta, omega)
    assert q2 == pytest.approx(q)
    assert v2 == pytest.approx(v)


def test_estimator_outputs_joint_coordinates_not_link_angles():
    """The link-2 IMU sees q1 + q2 and q1' + q2'; the estimator returns q2 and q2' (docs/errata.md §13)."""
    q, w = [0.4, 0.7], [0.2, -0.3]
    est = ArmEstimator(2, alpha=0.0)
    est.update(imu_at_rest(q, omega=w), 0)
    x = est.state()
    assert x[:2] == pytest.approx(q, abs=2e-3)
    assert x[2:] == pytest.approx(w, abs=2e-3)


def test_link_angles_standard_mounting():
    theta_a, rate = link_angles(np.array(imu_at_rest([0.0, 0.0])), Calibration.nominal(2))
    assert theta_a == pytest.approx([0.0, 0.0], abs=1e-3)
    theta_a, _ = link_angles(np.array(imu_at_rest([-math.pi / 2, 0.5])), Calibration.nominal(2))
    assert theta_a == pytest.approx([-math.pi / 2, -math.pi / 2 + 0.5], abs=1e-3)


def test_calibration_recovers_gyro_bias_and_mount_offset():
    rng = np.random.default_rng(0)
    pose = [0.1, 0.3]
    mount, bias = (0.04, -0.03), (0.02, -0.015)
    base = np.array(imu_at_rest(pose, mount, bias), float)
    samples = base + rng.normal(0, [30, 30, 2], size=(500, 2, 3))
    cal = calibrate_static(samples, pose)
    assert cal.gyro_bias == pytest.approx(bias, abs=5e-4)
    # the calibrated estimator reads the true pose at a *different* pose too
    est = ArmEstimator(2, alpha=0.0, calibration=cal)
    other = [-0.8, 1.2]
    est.update(imu_at_rest(other, mount, bias), 0)
    assert est.state()[:2] == pytest.approx(other, abs=3e-3)
    assert est.state()[2:] == pytest.approx([0, 0], abs=2e-3)
    uncal = ArmEstimator(2, alpha=0.0)
    uncal.update(imu_at_rest(other, mount, bias), 0)
    assert abs(uncal.state()[0] - other[0]) > 0.03     # without calibration the offset shows


def test_calibration_refuses_a_moving_arm_and_few_samples():
    pose = [0.0, 0.0]
    moving = np.array([imu_at_rest(pose, omega=(math.sin(k / 5), 0.0)) for k in range(100)], float)
    with pytest.raises(CalibrationError, match="moved"):
        calibrate_static(moving, pose)
    with pytest.raises(CalibrationError):
        calibrate_static(np.zeros((3, 2, 3)), pose)


def test_calibration_json_roundtrip(tmp_path):
    cal = Calibration([0.01, 0.02], [1.5, 1.6])
    path = tmp_path / "cal.json"
    cal.save(str(path))
    assert Calibration.load(str(path)) == cal


def test_estimator_uses_device_timestamps_for_dt():
    """A dropped sample lengthens one step: the gyro integration stays right."""
    est = ArmEstimator(2, alpha=1.0)
    w = (1.0, 0.0)
    est.update(imu_at_rest([0.0, 0.0], omega=w), 0)
    for t_us in (2000, 4000, 8000, 10000):          # 6000 missing
        est.update(imu_at_rest([0.0, 0.0], omega=w), t_us)
    assert est.state()[0] == pytest.approx(0.010, abs=1e-4)


def _synthetic_counts(pose, theta0, bias, sign=1, k=50, noise=0.0, seed=0):
    """Counts of an arm at rest in `pose`: the chip sees u = (cos phi, sin phi), phi = s (theta0 -
    theta) (eq. (54) inverted) plus its accelerometer bias (g)."""
    from teleop_drake.hardware.estimation import ACCEL_LSB_PER_G

    rng = np.random.default_rng(seed)
    theta = np.cumsum(pose)
    out = np.zeros((k, len(pose), 3))
    for i in range(len(pose)):
        phi = sign * (theta0[i] - theta[i])
        out[:, i, 0] = (np.cos(phi) + bias[i][0] + noise * rng.standard_normal(k)) * ACCEL_LSB_PER_G
        out[:, i, 1] = (np.sin(phi) + bias[i][1] + noise * rng.standard_normal(k)) * ACCEL_LSB_PER_G
    return np.round(out)


def test_multi_pose_calibration_recovers_the_accelerometer_bias_and_mounting():
    from teleop_drake.hardware.estimation import calibrate_poses

    theta0, bias = [1.55, 1.60], [[0.02, -0.015], [-0.01, 0.025]]
    poses = [(0.2, 0.3), (-0.8, 0.6), (0.9, -0.5)]
    cal = calibrate_poses([_synthetic_counts(q, theta0, bias, seed=j) for j, q in enumerate(poses)], poses)
    assert cal.theta0 == pytest.approx(theta0, abs=2e-4)
    assert np.asarray(cal.accel_bias) == pytest.approx(np.asarray(bias), abs=3e-4)
    assert max(cal.residual["rms_g"]) < 1e-3


def test_single_pose_cannot_see_the_bias_but_multi_pose_removes_its_angle_error():
    """One pose folds the bias into theta0 (the docstring's limit); the angle read at another pose
    is then off by about |b| / g, the multi-pose calibration is not."""
    from teleop_drake.hardware.estimation import calibrate_poses, link_angles

    theta0, bias = [1.55, 1.60], [[0.03, 0.0], [0.0, 0.03]]
    poses = [(0.0, 0.0), (-1.2, 0.6)]
    samples = [_synthetic_counts(q, theta0, bias) for q in poses]
    single = calibrate_static(samples[0], poses[0])
    multi = calibrate_poses(samples, poses)
    truth = np.cumsum(poses[1])
    err_single = np.abs(link_angles(samples[1].mean(axis=0), single)[0] - truth).max()
    err_multi = np.abs(link_angles(samples[1].mean(axis=0), multi)[0] - truth).max()
    assert err_single > 0.01
    assert err_multi < 1e-3


def test_pose_check_flags_a_wrong_pose_with_the_numbers():
    from teleop_drake.hardware.estimation import check_pose

    counts = _synthetic_counts((0.0, 0.0), [math.pi / 2 + 0.01, math.pi / 2 - 0.02], [[0, 0], [0, 0]])
    assert check_pose(calibrate_static(counts, (0.0, 0.0)).theta0) == ""
    complaint = check_pose(calibrate_static(counts, (-math.pi / 2, 0.0)).theta0)   # stated: hanging
    assert "link 1 -89.4 deg" in complaint


def test_calibration_refuses_a_moving_accelerometer():
    counts = _synthetic_counts((0.0, 0.0), [1.57, 1.57], [[0, 0], [0, 0]], noise=0.1)
    with pytest.raises(CalibrationError, match="accelerometer std"):
        calibrate_static(counts, (0.0, 0.0))
