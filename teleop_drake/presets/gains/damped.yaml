name: damped
description: >-
  The paper's controller structure with much larger momentum damping and a weaker coupling
  (errata item 9): f21 = f55 = -I, f22 = f56 = -50 I, f23 = f57 = -0.5 I, f24 = f58 = -0.01 I.
local: {position: [-1.0], damping: [-50.0], coupling: [-0.5], integral: [-0.01]}
remote: {position: [-1.0], damping: [-50.0], coupling: [-0.5], integral: [-0.01]}
certificate: "frozen-inertia certificate reported to pass at h = 0.8/0.79, mu = 0.72/0.75 (errata item 9); see `teleop-drake stability check`"
system: nominal
