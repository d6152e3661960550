name: three_link
description: "3-DOF spatial arm (package://teleop_drake/models/three_link_arm.urdf, a package\
  \ path): scenario 2 with 3-joint initial states and forces; used\
  \ by stability check/margin/synthesize --config (docs/theory.md \xA73, \xA75.5)."
controller: ida-pbc
gains: certified-uncertain-rigorous
params:
  pd:
    kp: [1.5]
    kd: [0.5]
  pd_gravity:
    kp: [1.0]
    kd: [1.0]
arm:
  model_file: package://teleop_drake/models/three_link_arm.urdf
  m1: 0.11
  m2: 0.14
  l1: 0.2
  l2: 0.18
  tip_frame: tip
  mass_uncertainty: 0.1
forward_delay:
  h: 0.8
  mu: 0.72
  profile:
    t_min: 0.1
    segment: 0.05
backward_delay:
  h: 0.79
  mu: 0.75
  profile:
    t_min: 0.1
    segment: 0.05
human:
  times: [0.0, 1.0, 2.0]
  values:
  - [0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0]
  - [0.05, 0.1, 0.02]
  stiffness: [0.0]
  damping: [0.0]
  active: false
  contact:
    enabled: false
    top: -0.25
    center: [0.15, 0.0]
    size: [0.8, 0.3, 0.05]
    stiffness: 20000.0
    dissipation: 1.0
    friction: 0.3
    stiction_tolerance: 0.01
environment:
  times: [0.0]
  values:
  - [0.0, 0.0, 0.0]
  stiffness: [0.0]
  damping: [0.0]
  active: false
  contact:
    enabled: false
    top: -0.25
    center: [0.15, 0.0]
    size: [0.8, 0.3, 0.05]
    stiffness: 20000.0
    dissipation: 1.0
    friction: 0.3
    stiction_tolerance: 0.01
payload:
  enabled: false
  mass: 0.08
  t_on: 60.0
  t_off: 140.0
initial:
  q_l: [0.0, 0.2, -0.3]
  v_l: [0.0, 0.0, 0.0]
  q_r: [0.1, 0.3, -0.2]
  v_r: [0.0, 0.0, 0.0]
simulation:
  duration: 60.0
  simulator:
    integration_scheme: auto
    max_step_size: 0.1
    accuracy: 0.0001
    use_error_control: true
    start_time: 0.0
    target_realtime_rate: 0.0
  log_period: 0.0
  q_bound: 6.283185307179586
  v_bound: 50.0
  seed: 0
  true_masses: true
  wall_time_limit: 0.0
  min_realtime_factor: 0.01
