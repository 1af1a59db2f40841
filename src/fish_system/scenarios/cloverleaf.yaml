# The paper's cloverleaf (Fig. 14): rose r = 10 sin(2 tau) needs up to ~20 m/s. Here
# r = R sin(2 tau) with R = 8 m (tip curvature 5 / R = 0.625 1/m = 58 % of the fish's tightest
# turn), flown at a constant 0.08 m/s from tau0 = pi/8; in 60 s the fish rounds one leaf tip.
name: cloverleaf
description: Cloverleaf rose r = 8 sin(2 tau) at 0.08 m/s with the sine's wave and current.
duration: 95.0          # s: acquisition (24-32 s, reported) + >= 60 s of reference clock
start: acquire          # issue 9: onto the path's start in trim, then the clock (paper: the
                        # paper's literal start, the clock runs from t = 0)
control_rate: 100.0
seed: 3
trajectory: {type: cloverleaf, radius: 8.0, speed: 0.08, tau0: 0.39269908169872414}
initial_state:
  offset: [0.005, 0.001, 0.005]
  nu: [0.05, 0.01, 0.01]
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
  curvature_over_tightest: 0.58
  wave_over_max_thrust: 0.22
  current_over_ref_speed: 0.25
