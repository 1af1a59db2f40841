# Tuning scenario: gains are tuned here, never on the scored scenarios (sine, spiral,
# cloverleaf). Same fish, a different sine, other disturbances and another seed.
name: tuning
description: Gain tuning only; differs from every scored scenario in path, waves and current.
duration: 80.0          # s: acquisition + 40 s of reference clock
start: acquire
control_rate: 100.0
seed: 7
# tau0 -0.9 (was -1.2, issue 9): at -1.2 the start sat in a bend the envelope refuses through
# this current (yaw rate 0.026 rad/s at 0.055 m/s through the water, limit 0.022 rad/s)
trajectory: {type: sine, amplitude: 2.6, speed: 0.07, tau0: -0.9}
initial_state:
  offset: [-0.01, 0.005, -0.01]
  nu: [0.04, 0.0, 0.0]
controller: {type: dob_asmc, gains: {}}
observer: {K: 0.78, enabled_from: 0.0}
disturbances:
  - {type: wave, amplitude: [0.018, 0.015, 0.001], omega: 0.8, phase: [0.3, 1.1, 2.0]}
  - {type: current_constant, velocity: [0.012, 0.012]}
events: []
