name: certified-robust
description: 'Synthesised by teleop-drake stability synthesize (uncertain system, grid of 27 symmetric
  gain sets around certified-uncertain-rigorous, position -6/-10/-14, damping -200, coupling
  -0.03/-0.05/-0.1, integral -0.5/-1/-1.5): (-10, -200, -0.03, -1)'
local:
  position: [-10.0]
  damping: [-200.0]
  coupling: [-0.03]
  integral: [-1.0]
remote:
  position: [-10.0]
  damping: [-200.0]
  coupling: [-0.03]
  integral: [-1.0]
certificate: 'global certificate (uncertain masses +-10 %, matrix mismatch and gravity-mismatch gradient
  as norm-bounded inputs) at h = 0.8/0.79, mu = 0.72/0.75, margin 1.84e-05; spectral abscissa at the
  bounds -0.218 1/s, max over the constant-delay grid -0.1993 1/s; scenario-2 simulation 60 s:
  converged, final |e| 0.00032 rad, final |q_dot| 3.9e-05 rad/s (teleop-drake stability synthesize)'
system: uncertain
