"""Loop-timing statistics of the hardware run, and the emulator's physics/IMU model."""

import math

import numpy as np
import pytest

from teleop_drake.hardware.diagram import loop_statistics
from teleop_drake.hardware.emulator import ArmDynamics, EmulatedArm, ImuConfig
from teleop_drake.hardware.estimation import ArmEstimator, Calibration


def test_loop_statistics_on_time_fraction():
    period = 0.005
    ticks = np.cumsum([period] * 99 + [period + 0.003, period - 0.003])   # one late tick: two bad periods
    stats = loop_statistics(np.concatenate([[0.0], ticks]), period, costs=np.full(101, 4e-4),
                            cpu=np.full(101, 3e-4))
    assert stats["periods"] == 101
    assert stats["on_time_fraction"] == pytest.approx(99 / 101)
    assert stats["compute_mean"] == pytest.approx(4e-4) and stats["cpu_mean"] == pytest.approx(3e-4)


def test_emulated_arm_hangs_still_and_falls_from_horizontal():
    arm = EmulatedArm(q0=(-math.pi / 2, 0.0))
    arm.held = False
    for _ in range(200):
        arm.step(0.002, (0, 0), enabled=False)
    assert arm.q == pytest.approx([-math.pi / 2, 0.0], abs=1e-9)          # hanging: equilibrium
    arm = EmulatedArm(q0=(0.0, 0.0))
    arm.held = False
    arm.step(0.01, (0, 0), enabled=False)
    assert arm.v[0] < -0.3                                                  # horizontal: it falls


def test_emulated_arm_energy_is_conserved_without_friction():
    dyn = ArmDynamics(friction=0.0)
    arm = EmulatedArm(dyn, q0=(0.3, 0.5))
    arm.held = False

    def energy():
        q1, q2 = arm.q
        v1, v2 = arm.v
        m11 = dyn.l2 ** 2 * dyn.m2 + dyn.l1 ** 2 * (dyn.m1 + dyn.m2) + 2 * dyn.l1 * dyn.l2 * dyn.m2 * math.cos(q2)
        m12 = dyn.l2 ** 2 * dyn.m2 + dyn.l1 * dyn.l2 * dyn.m2 * math.cos(q2)
        m22 = dyn.l2 ** 2 * dyn.m2
        kin = 0.5 * (m11 * v1 * v1 + 2 * m12 * v1 * v2 + m22 * v2 * v2)
        pot = 9.81 * ((dyn.m1 + dyn.m2) * dyn.l1 * math.sin(q1) + dyn.m2 * dyn.l2 * math.sin(q1 + q2))
        return kin + pot

    e0 = energy()
    for _ in range(500):
        arm.step(0.002, (0, 0), enabled=False)
    assert energy() == pytest.approx(e0, abs=1e-6)


def test_emulated_imus_read_the_pose_at_rest():
    """Ideal IMUs (no bias, noise, mounting error) at rest give back the joint pose (errata 13)."""
    imu = ImuConfig(gyro_bias=[0, 0], accel_bias=[[0, 0], [0, 0]], mount_error=[0, 0], gyro_noise=0, accel_noise=0)
    for q in ((0.0, 0.0), (0.4, -0.9), (-1.2, 2.0)):
        arm = EmulatedArm(imu=imu, q0=q)
        est = ArmEstimator(2, alpha=0.0, calibration=Calibration.nominal(2))
        est.update(arm.imu_counts(), 0)
        assert est.state()[:2] == pytest.approx(q, abs=1e-3)
