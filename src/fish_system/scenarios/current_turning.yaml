# A current that turns: the fish crosses an eddy. An eddy of radius R_e = 5 m seen by a fish
# swimming at 0.08 m/s turns the current's direction at about U / R_e = 0.016 rad/s (a tidal
# current turns 100x slower, 2 pi in 12.42 h). Speed 0.02 m/s = 25 % of the reference speed,
# the default scenario's cross current; in 60 s it turns by 55 degrees
# (fish_plant.disturbances.TurningCurrent). A current is a velocity, not a force: the current
# estimate of the guidance answers it, the NDO does not see it.
name: current_turning
description: >-
  A 0.02 m/s current turning at 0.016 rad/s (an eddy of 5 m radius crossed at 0.08 m/s) on the
  default sine.
seed: 13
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
controller: {type: dob_asmc, gains: {}}
observer: {K: 0.78, enabled_from: 0.0, kind: internal_model, frequencies: [0.314]}
disturbances:
  - type: current_turning
    speed: 0.02         # m/s, 25 % of the reference speed (as sine.yaml's cross current)
    heading: -1.5707963267948966   # rad, across the sine's axis at the start (as sine.yaml)
    turn_rate: 0.016    # rad/s, U / R_e for a 5 m eddy at 0.08 m/s
events: []
ratios:
  current_over_ref_speed: 0.25
