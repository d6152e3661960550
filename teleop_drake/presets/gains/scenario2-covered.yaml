name: scenario2-covered
description: 'Synthesised by teleop-drake stability synthesize --scenario scenario2 (symmetric sets
  around certified-robust, the level ratio maximised jointly with v_max): (-10, -400, -0.03, -0.3).
  Not the default: its spectral abscissa at the delay bounds is -0.061 1/s (the default needs <= -0.15)'
local:
  position: [-10.0]
  damping: [-400.0]
  coupling: [-0.03]
  integral: [-0.3]
remote:
  position: [-10.0]
  damping: [-400.0]
  coupling: [-0.03]
  integral: [-0.3]
certificate: 'scenario certificate for scenario 2 as configured (its start, forces, delays h = 0.8/0.79,
  mu = 0.72/0.75, masses +-10 %): covered at v_max = 22.8 rad/s, force bound 0.653 N m >= 0.632 N m
  (teleop-drake stability check --scenario scenario2 --gains scenario2-covered)'
system: uncertain
