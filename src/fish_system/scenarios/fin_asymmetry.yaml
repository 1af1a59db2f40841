# A fin asymmetry: the tail servo's zero is 7 degrees off (a servo horn on a 25-tooth spline
# moves in 14.4-degree teeth; trimming it to within half a tooth leaves up to 7 degrees), and a
# sensor pod of 9 cm^2 frontal area rides 0.04 m to the right of the centre line. At the
# swimming speed's thrust (the drag at 0.08 m/s, 39 mN) the offset turns the fin's thrust:
# Fy = F sin 7 deg = 4.8 mN, Tz = -c_t Fy = -0.48 mN m; the pod's drag 1/2 rho C_D A u^2 = 3.0 mN
# (C_D = 1) at 0.04 m adds -0.12 mN m. Total yaw torque -0.60 mN m, 9.5 % of the fin's yaw
# authority (6.3 mN m) (fish_plant.disturbances.FinAsymmetry).
name: fin_asymmetry
description: >-
  Tail servo 7 degrees off zero plus a side sensor pod: 4.8 mN side force, -0.60 mN m yaw
  torque, on the default sine.
seed: 15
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
  - type: fin_asymmetry
    bias_offset: 0.12217304763960307   # rad, 7 degrees
    thrust: 0.03936     # N, drag X_u u + X_uu u^2 at 0.08 m/s (FishParams)
    lever: 0.10         # m, c_t (fish_params.yaml)
    extra_yaw_torque: -0.000118   # N m, the pod: 0.04 m x 1/2 1025 x 1.0 x 9e-4 x 0.08^2
events: []
ratios:
  yaw_torque_over_max_yaw_torque: 0.095
