# The paper's experiment of Figs. 4-11: sine reference, wave force and current, DOB-ASMC.
# The paper's eta_d = [t, sin t] needs 1.0-1.41 m/s; this fish cruises at 0.125 m/s, so the
# sine is shrunk to amplitude a = 2.0 m (x = a tau, y = a sin tau) and flown at a constant
# 0.08 m/s (NOTES.md "Speeds"). Disturbances are scaled to the fin's authority (NOTES.md
# "Disturbance"). The ratios below are checked by tests/unit/test_scenarios_shipped.py.
name: sine
description: >-
  Figs. 4-11 of the paper, time-scaled: sine of amplitude 2.0 m at 0.08 m/s, wave force
  0.02 N / 0.02 N / 0.0013 N m at 1 rad/s on every axis, cross current 0.02 m/s.
duration: 95.0          # s: acquisition (24-32 s, reported) + >= 60 s of reference clock
start: acquire          # issue 9: onto the path's start in trim, then the clock (paper: the
                        # paper's literal start, the clock runs from t = 0)
control_rate: 100.0     # Hz
seed: 1
trajectory:
  type: sine
  amplitude: 2.0        # m: peak curvature 0.5 1/m = 46 % of the tightest turn (1.08 1/m)
  speed: 0.08           # m/s: 64 % of the cruise speed at 3.3 Hz (0.125 m/s)
  tau0: 0.7853981633974483   # rad (pi/4): the crest's bend falls mid-run, at t = 16 s
initial_state:
  offset: [0.005, 0.001, 0.005]   # paper Section 4 eta0, taken relative to eta_d(0)
  nu: [0.05, 0.01, 0.01]          # paper Section 4 v0
controller:
  type: dob_asmc
  gains:                # defaults of GuidanceGains / SmcGains (docs/design.md), but:
    # the acquisition judges the trim of the mean track over one period of the wave below
    # (2 pi / 1 rad/s = 6.283 s): the wave swings the fish across the path and in surge by
    # about the tolerances, so at strength 1.5 (the robustness campaign) an instantaneous
    # gate rarely held for 2 s (docs/design.md 6a, "In waves")
    acq_window: 6.283185307179586   # s, 2 pi / omega of the wave (Section 4's 1 rad/s)
observer:
  K: 0.78               # paper Section 4
  enabled_from: 0.0
disturbances:
  - type: wave          # the paper's F = A sin(t) on every axis (Section 4), body frame
    amplitude: [0.02, 0.02, 0.0013]   # N, N, N m: 22 % of the largest mean thrust (0.089 N)
                                      # and 21 % of the largest mean yaw torque (0.0063 N m)
    omega: 1.0          # rad/s, paper Section 4
  - type: current_constant
    velocity: [0.0, -0.02]   # m/s: 25 % of the reference speed, across the sine's axis
events: []
ratios:                 # stated here, checked against FishParams by a test
  ref_speed_over_cruise: 0.64        # >= 0.5
  curvature_over_tightest: 0.46      # >= 0.3
  wave_over_max_thrust: 0.22         # >= 0.2
  current_over_ref_speed: 0.25       # >= 0.2
