name: scenario1
description: >-
  Section 4.1.1: non-passive interaction forces with known passive part, S_l = D_l = S_r = D_r = I
  (eqs. 13-14), tau_h0 / tau_e0 the default bounded profiles (see teleop_drake/config.py).
human: {stiffness: [1.0], damping: [1.0]}
environment: {stiffness: [1.0], damping: [1.0]}
