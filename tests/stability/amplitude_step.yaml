name: amplitude-step
description: >-
  A run for the amplitude form of the scenario certificate (docs/theory.md §8.2): scenario 2's structure (no
  passive part) with a 3 mrad start offset and a step of the human force at 0.5 s (a 1 ms ramp: a step for the
  certificate, which takes any shape with |tau0(t)| <= F); the tests scale the step and replace it by a square wave.
gains: scenario2-covered
initial: {q_l: [0.0, 0.0], q_r: [0.003, 0.003]}
human:
  times: [0.0, 0.5, 0.501]
  values: [[0.0, 0.0], [0.0, 0.0], [0.008, 0.004]]
  stiffness: [0.0]
  damping: [0.0]
environment:
  times: [0.0]
  values: [[0.0, 0.0]]
  stiffness: [0.0]
  damping: [0.0]
simulation: {duration: 3.0}
