# Offshore: everything above at once, each at the strength argued in its own scenario file
# (swell.yaml, wave_drift.yaml, current_turning.yaml, tether.yaml, fin_asymmetry.yaml), except
# the swell: a day with a very low swell, H = 0.05 m at 10 s (orbital 0.015 m/s at 1 m depth,
# 24 mm excursion at 0.63 rad/s). Forces: wave drift (mean 20 mN, 20 s groups), tether drag
# (19.7 mN against the surge), fin asymmetry (4.8 mN, -0.60 mN m); velocities: the swell's and
# the chop's orbital currents and a 0.02 m/s current turning at 0.016 rad/s. Together the
# forces reach up to 51 mN on the surge axis, 57 % of the largest mean thrust (0.089 N).
name: offshore
description: >-
  Wave drift, tether, fin asymmetry, a turning current, a very low swell and a chop's orbital
  current together, on the default sine.
seed: 16
start: acquire          # issue 10: acquisition, then the fixed scoring window (fish-compare)
duration: 60.0          # s, issue 10: 60 s runs (the surge and lateral time constants are ~4.5 s)
control_rate: 100.0     # Hz
trajectory:             # the default sine (sine.yaml): amplitude 2.0 m at 0.08 m/s
  type: sine
  amplitude: 2.0
  speed: 0.08
  tau0: 0.7853981633974483
initial_state:
  offset: [0.005, 0.001, 0.005]   # paper Section 4 eta0, relative to eta_d(0)
  nu: [0.05, 0.01, 0.01]          # paper Section 4 v0
controller:
  type: dob_asmc
  gains:
    # the acquisition's cross-track tolerance: the default 10 mm cannot hold while the waves
    # carry the fish by their orbital excursion, which no controller here can follow (the
    # lateral loop's bandwidth is ~0.2 1/s, the swell's 0.63 rad/s): the swell's excursion
    # 24 mm (H/2 e^(-k z) at 1 m) plus the chop's 10 mm (0.052 m/s / 5.2 rad/s) plus the
    # default 10 mm is 44 mm (docs/baselines.md, "acquisition")
    acq_tol_position: 0.044
    # issue 10: the wave filter of the current estimate, 0.2 rad/s: 2.6x below the lowest
    # swell frequency (12 s, 0.52 rad/s), 12x above a turning current's 0.016 rad/s
    # (docs/design.md 6.1); shared by every controller's guidance
    current_cutoff: 0.2
observer: {K: 0.78, enabled_from: 0.0, kind: internal_model, frequencies: [0.314]}  # the groups
disturbances:
  - {type: wave_drift, height: 0.08, period: 1.2, depth: 0.5, reflection: 0.3, length: 0.45,
     group_period: 20.0, modulation: 0.5, direction: 0.5}
  - {type: wave_orbital, height: 0.08, period: 1.2, depth: 0.5, direction: 0.5}
  - {type: wave_orbital, height: 0.05, period: 10.0, depth: 1.0, direction: 0.5}
  - {type: current_turning, speed: 0.02, heading: -1.5707963267948966, turn_rate: 0.016}
  - {type: tether, length: 5.0, diameter: 0.002, tow_speed: 0.08, current: [0.0, -0.02]}
  - {type: fin_asymmetry, bias_offset: 0.12217304763960307, thrust: 0.03936, lever: 0.10,
     extra_yaw_torque: -0.000118}
events: []
ratios:
  drift_mean_over_max_thrust: 0.22
  tether_over_max_thrust: 0.22
  yaw_torque_over_max_yaw_torque: 0.095
  current_over_ref_speed: 0.25
