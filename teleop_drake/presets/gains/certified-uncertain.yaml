name: certified-uncertain
description: 'Synthesised by teleop-drake stability synthesize (uncertain system,
  grid of 144 symmetric gain sets): (-3, -200, -0.1, -0.1)'
local:
  position: [-3.0]
  damping: [-200.0]
  coupling: [-0.1]
  integral: [-0.1]
remote:
  position: [-3.0]
  damping: [-200.0]
  coupling: [-0.1]
  integral: [-0.1]
certificate: 'global certificate (uncertain, relative delta_M reading) at h = 0.8/0.79,
  mu = 0.72/0.75, margin 0.0142; spectral abscissa at the bounds -0.06418 1/s, max
  over the constant-delay grid -0.06264 1/s; scenario-2 simulation 60 s: bounded,
  final |e| 0.012 rad, final |q_dot| 0.00046 rad/s (teleop-drake stability synthesize)'
