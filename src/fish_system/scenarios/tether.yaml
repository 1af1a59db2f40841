# A tether: a 5 m fibre-optic line of 2 mm (a common ROV micro-tether size) trailed by the
# fish. Cross-flow drag 1/2 rho C_D d l v^2 with C_D = 1.2 (circular cylinder at Re ~ 160,
# Hoerner 1965), half of it carried by the fish: at the swimming speed 0.08 m/s a constant
# 19.7 mN against the surge, 22 % of the largest mean thrust (0.089 N); the 0.02 m/s cross
# current on the line adds a world-frame pull of 1.2 mN (fish_plant.disturbances.TetherDrag).
name: tether
description: >-
  Drag of a 5 m, 2 mm tether (19.7 mN against the surge, 1.2 mN across) plus the default
  0.02 m/s cross current, on the default sine.
seed: 14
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
  - type: tether
    length: 5.0         # m, wetted length
    diameter: 0.002     # m, fibre-optic micro-tether
    tow_speed: 0.08     # m/s, the reference speed
    current: [0.0, -0.02]   # m/s, the same cross current as below, acting on the line
  - type: current_constant
    velocity: [0.0, -0.02]  # m/s, the default scenario's cross current
events: []
ratios:
  tether_over_max_thrust: 0.22
