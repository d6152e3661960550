name: certified-uncertain-rigorous
description: 'Confirmed by the teleop-drake stability synthesize pipeline (uncertain
  system): (-3, -200, -0.05, -0.3), found by a scan around certified-uncertain'
local:
  position: [-3.0]
  damping: [-200.0]
  coupling: [-0.05]
  integral: [-0.3]
remote:
  position: [-3.0]
  damping: [-200.0]
  coupling: [-0.05]
  integral: [-0.3]
certificate: 'global certificate (uncertain masses +-10 %, matrix mismatch as norm-bounded
  inputs, gravity mismatch not covered; with it, as in
  certified-robust: no certificate) at h = 0.8/0.79,
  mu = 0.72/0.75, margin 0.000141; spectral abscissa at the bounds -0.2018 1/s, max
  over the constant-delay grid -0.1949 1/s; scenario-2 simulation 60 s: converged,
  final |e| 0.00076 rad, final |q_dot| 6.2e-05 rad/s (teleop-drake stability synthesize)'
system: uncertain
