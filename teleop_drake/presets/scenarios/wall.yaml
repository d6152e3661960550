name: wall
description: >-
  A physical environment: a rigid table 0.25 m below the remote arm's shoulder, modelled with Drake
  point contact (compliant, Hunt-Crossley dissipation, Coulomb friction), so tau_e is the contact
  torque the remote plant computes (no eq. 14 terms: tau_e0 = 0, S_r = D_r = 0). The operator's
  hand is a spring-damper (eq. 13 with S_l = 2, D_l = 0.1) towards the target q* = [-1.2, 0] held
  from 2 s to 12 s (tau_h0 = S_l q*): the local arm's first joint turns down from horizontal, the
  remote arm follows through the delays and its tip meets the table near q1 = -0.65 rad; when the
  operator lets go, both arms come back up. The P+d law is used because IDA-PBC's f21 q term (a
  spring to q = 0 on each side) with the certified gains keeps the remote arm above the table for
  this hand. See docs/environment.md.
controller: pd
initial:
  q_l: [0.0, 0.0]
  q_r: [0.0, 0.0]
human:
  times: [0.0, 2.0, 3.0, 12.0, 13.0]
  values: [[0.0, 0.0], [0.0, 0.0], [-2.4, 0.0], [-2.4, 0.0], [0.0, 0.0]]
  stiffness: [2.0]
  damping: [0.1]
environment:
  times: [0.0]
  values: [[0.0, 0.0]]
  stiffness: [0.0]
  damping: [0.0]
  contact:
    enabled: true
    top: -0.25
    center: [0.15, 0.0]
    size: [0.8, 0.3, 0.05]
    stiffness: 2.0e4
    dissipation: 1.0
    friction: 0.3
    stiction_tolerance: 0.01
simulation:
  duration: 20.0
  # the P+d damping and the contact are stiff: an implicit integrator takes far fewer steps
  simulator: {integration_scheme: radau3, max_step_size: 0.05, accuracy: 1.0e-4, use_error_control: true}
