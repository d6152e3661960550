name: paper-uncertain
description: >-
  Table II of the paper, uncertain system, as printed: f21 = f55 = -1.3 I, f22 = f56 = -14 I,
  f23 = f57 = -1.5 I, f24 = f58 = -0.01 I.
local: {position: [-1.3], damping: [-14.0], coupling: [-1.5], integral: [-0.01]}
remote: {position: [-1.3], damping: [-14.0], coupling: [-1.5], integral: [-0.01]}
certificate: "none: Theorem 1 is infeasible for every gain (errata item 5)"
system: uncertain
