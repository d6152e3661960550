name: scenario2
description: >-
  Section 4.1.2 / Assumption 5: non-passive interaction forces with no passive part,
  tau_h = tau_h0, tau_e = tau_e0 (S = D = 0).
human: {stiffness: [0.0], damping: [0.0]}
environment: {stiffness: [0.0], damping: [0.0]}
