name: certified-uncertain
description: 'Synthesised by teleop-drake stability synthesize (uncertain system,
  grid of 192 symmetric gain sets): (-3, -200, -0.1, -0.3)'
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
certificate: 'frozen certificate (uncertain masses +-10 %, matrix mismatch and gravity-mismatch
  gradient as norm-bounded inputs) at h = 0.8/0.79, mu = 0.72/0.75, margin 3.53e-05; no global
  certificate (the synthesis that chose it certified it globally under the scalar-beta reading,
  which docs/theory.md section 5 withdraws); spectral abscissa at the bounds -0.2044 1/s, max
  over the constant-delay grid -0.1888 1/s; scenario-2 simulation 60 s: converged, final |e|
  0.00068 rad, final |q_dot| 9.2e-05 rad/s (teleop-drake stability synthesize; certificate
  re-judged by teleop-drake stability check)'
system: uncertain
