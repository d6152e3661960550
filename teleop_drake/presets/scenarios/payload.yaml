name: payload
description: >-
  Section 4.2 experiment in simulation: the operator pushes the local arm briefly (t = 5, 14, 68 s),
  the remote arm moves freely to t = 60 s, then carries an 80 g payload at its tip until t = 140 s.
  No passive parts (S = D = 0).
human:
  times: [0.0, 4.5, 5.0, 5.5, 13.5, 14.0, 14.5, 67.5, 68.0, 68.5]
  values: [[0, 0], [0, 0], [0.15, 0.05], [0, 0], [0, 0], [-0.15, -0.05], [0, 0], [0, 0], [0.1, 0.05], [0, 0]]
  stiffness: [0.0]
  damping: [0.0]
environment:
  times: [0.0]
  values: [[0.0, 0.0]]
  stiffness: [0.0]
  damping: [0.0]
payload: {enabled: true, mass: 0.08, t_on: 60.0, t_off: 140.0}
simulation: {duration: 140.0}
