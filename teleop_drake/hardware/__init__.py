"""The hardware path of paper Section 4.2: two real (or emulated) 2-DOF arms over serial ports.

* :mod:`.protocol` -- frames with CRC-16/CCITT-FALSE, messages (``hardware/PROTOCOL.md``);
* :mod:`.estimation` -- complementary filter (eq. (54)) per link, calibration, docs/errata.md §13;
* :mod:`.motor` -- torque <-> PWM duty motor model with limits;
* :mod:`.serial_arm` -- ``ArmLink`` (port, decoder, estimator, faults) and the ``SerialArm``
  System with the MultibodyPlant's ports (``actuation`` in, ``state`` out);
* :mod:`.emulator` -- emulated devices on pseudo-terminals, with fault injection;
* :mod:`.diagram` -- the teleoperation diagram on two SerialArms, paced to real time;
* :mod:`.cli` -- ``teleop-drake hardware emulate | run | calibrate``.
"""
