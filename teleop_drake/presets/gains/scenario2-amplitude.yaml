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
  covered (teleop-drake stability check --scenario scenario2 --gains scenario2-amplitude)'
system: uncertain
