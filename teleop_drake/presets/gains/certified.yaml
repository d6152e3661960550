name: certified
description: 'Synthesised by teleop-drake stability synthesize (nominal system, grid
  of 192 symmetric gain sets): (-3, -200, -0.1, -0.3)'
local:
  position: [-3.0]
  damping: [-200.0]
  coupling: [-0.1]
  integral: [-0.3]
remote:
  position: [-3.0]
  damping: [-200.0]
  coupling: [-0.1]
  integral: [-0.3]
certificate: 'global certificate (nominal) at h = 0.8/0.79, mu = 0.72/0.75, margin
  0.00609; spectral abscissa at the bounds -0.2048 1/s, max over the constant-delay
  grid -0.1891 1/s; scenario-2 simulation 60 s: converged, final |e| 0.00068 rad,
  final |q_dot| 9.2e-05 rad/s (teleop-drake stability synthesize)'
system: nominal
