name: paper
description: >-
  Table II of the paper, nominal system, as printed: f21 = f55 = -I, f22 = f56 = -12 I,
  f23 = f57 = -1.5 I, f24 = f58 = -0.01 I. Unstable without passive interaction forces
  (errata item 7): scenario 2 diverges.
local: {position: [-1.0], damping: [-12.0], coupling: [-1.5], integral: [-0.01]}
remote: {position: [-1.0], damping: [-12.0], coupling: [-1.5], integral: [-0.01]}
certificate: "none: Theorem 1 is infeasible for every gain (errata item 5)"
system: nominal
