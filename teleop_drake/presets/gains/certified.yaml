name: certified
description: 'Synthesised by teleop-drake stability synthesize (nominal system, grid
  of 144 symmetric gain sets): (-1, -100, -0.1, -0.1)'
local:
  position: [-1.0]
  damping: [-100.0]
  coupling: [-0.1]
  integral: [-0.1]
remote:
  position: [-1.0]
  damping: [-100.0]
  coupling: [-0.1]
  integral: [-0.1]
certificate: 'global certificate (nominal) at h = 0.8/0.79, mu = 0.72/0.75, margin
  0.0012; spectral abscissa at the bounds -0.179 1/s, max over the constant-delay
  grid -0.1683 1/s; scenario-2 simulation 60 s: converged, final |e| 0.0025 rad, final
  |q_dot| 0.00079 rad/s (teleop-drake stability synthesize)'
