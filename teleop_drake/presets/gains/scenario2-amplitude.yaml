name: scenario2-amplitude
description: 'Found by teleop-drake stability synthesize --scenario scenario2 (forces by amplitude,
  docs/theory.md §8.2; symmetric sets, the tolerated amplitude maximised jointly with v_max and the slow
  part''s decay rate): (-100, -3200, -0.03, -10). Stiff, heavily damped and with a fast integral mode;
  not the default (its torques at the scenario-2 start exceed the rig''s tau_max, see the certificate field)'
local:
  position: [-100.0]
  damping: [-3200.0]
  coupling: [-0.03]
  integral: [-10.0]
remote:
  position: [-100.0]
  damping: [-3200.0]
  coupling: [-0.03]
  integral: [-10.0]
certificate: 'scenario certificate for scenario 2 as configured, forces by amplitude (any |tau_h0(t)|,
  |tau_e0(t)| <= F, steps included; its start, delays h = 0.8/0.79, mu = 0.72/0.75, masses +-10 %):
  covered at v_max = 22.8 rad/s, alpha = 0.08 1/s, force bound 0.716 N m >= 0.632 N m, error bound
  0.655 rad, speed bound 20.1 rad/s (teleop-drake stability check --scenario scenario2 --gains
  scenario2-amplitude); spectral abscissa at the bounds -0.220 1/s; scenario-2 simulation 60 s converged,
  peak torque 13.5 N m at the start (remote arm, the 0.1 rad offset times f55), <= 0.87 N m after 2 s'
system: uncertain
