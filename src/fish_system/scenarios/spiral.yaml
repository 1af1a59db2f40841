# The paper's Archimedean spiral (Fig. 13): r = 20 + 15 tau, x = 0.05 r cos tau,
# y = 0.05 r sin tau needs more than 1 m/s. Here r = r0 + k tau with r0 = 2.0 m, k = 1.0 m/rad
# (the paper's 1 m + 0.75 m/rad, doubled in r0 and grown by 4/3 in k so the start curvature,
# the tightest of the spiral, is 0.54 1/m = 50 % of the fish's tightest turn), flown at a
# constant 0.08 m/s. Same disturbances as the sine, so the comparison differs only in the path.
name: spiral
description: Archimedean spiral r = 2.0 + 1.0 tau at 0.08 m/s with the sine's wave and current.
duration: 95.0          # s: acquisition (24-32 s, reported) + >= 60 s of reference clock
start: acquire          # issue 9: onto the path's start in trim, then the clock (paper: the
                        # paper's literal start, the clock runs from t = 0)
control_rate: 100.0
seed: 2
trajectory: {type: spiral, r0: 2.0, k: 1.0, speed: 0.08}
initial_state:
  offset: [0.005, 0.001, 0.005]   # paper Section 4 eta0, relative to eta_d(0)
  nu: [0.05, 0.01, 0.01]          # paper Section 4 v0
controller:
  type: dob_asmc
  # trim judged on the mean track over one period of the wave (2 pi / 1 rad/s; sine.yaml)
  gains: {acq_window: 6.283185307179586}
observer: {K: 0.78, enabled_from: 0.0}
disturbances:
  - {type: wave, amplitude: [0.02, 0.02, 0.0013], omega: 1.0}
  - {type: current_constant, velocity: [0.0, -0.02]}
events: []
ratios:
  ref_speed_over_cruise: 0.64
  curvature_over_tightest: 0.50
  wave_over_max_thrust: 0.22
  current_over_ref_speed: 0.25
