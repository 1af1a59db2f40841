# Second-order wave drift from a wind chop. Short waves (T = 1.2 s, 2.25 m long, k L = 1.26)
# are reflected in part by a body of the fish's length; the reflected part pushes it with the
# mean drift force 1/2 rho g A^2 R^2 L e^{-2 k z} (Maruo 1960; Faltinsen 1990 Sec. 5.3), which
# beats with the wave group (Newman's approximation): slowly varying, non-zero mean, ~ H^2
# (fish_plant.disturbances.WaveDriftForce). Strength: H = 0.08 m (a light breeze's wavelets,
# Beaufort 2, 0.1-0.3 m, at their low end), the fish at 0.5 m depth, R = 0.3 (assumed: a
# slender submerged body reflects less than a floating one of the same kL; a submerged
# circular cylinder reflects nothing, Dean 1948), a wave group of 20 s with 50 % modulation:
# mean 20 mN = 22 % of the largest mean thrust (0.089 N), peak 30 mN = 34 %. The chop's own
# first-order part comes with it, as its orbital current: 0.052 m/s, 9.9 mm excursion at
# 5.2 rad/s, which no controller can follow (a floor of about 7 mm RMS on the tracking error).
name: wave_drift
description: >-
  Wave drift of a 0.08 m, 1.2 s chop at 0.5 m depth: mean 20 mN, 20 s wave groups, with the
  chop's orbital current, on the default sine.
seed: 12
start: paper            # the clock runs from t = 0, scored over t >= 20 s (LATE_FROM): the
                        # acquisition's 10 mm cross-track tolerance cannot hold while the waves
                        # move the fish by their orbital excursion (docs/baselines.md)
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
    # issue 10: the wave filter of the current estimate, 0.2 rad/s: 2.6x below the lowest
    # swell frequency (12 s, 0.52 rad/s), 12x above a turning current's 0.016 rad/s
    # (docs/design.md 6.1); shared by every controller's guidance
    current_cutoff: 0.2
observer: {K: 0.78, enabled_from: 0.0, kind: internal_model, frequencies: [0.314]}  # 2 pi / 20 s
disturbances:
  - type: wave_drift
    height: 0.08        # m, wind chop (Beaufort 2 wavelets, low end)
    period: 1.2         # s, 2.25 m long in deep water
    depth: 0.5          # m
    reflection: 0.3     # -, assumed (see above)
    length: 0.45        # m, Table 1 body length, beam on to the waves
    group_period: 20.0  # s, the wave groups' beat (about 16 waves per group)
    modulation: 0.5     # -, envelope depth of the squared amplitude
    direction: 0.5      # rad, the waves' direction of travel (ENU)
  - type: wave_orbital  # the chop's first-order part: the water's orbital velocity
    height: 0.08
    period: 1.2
    depth: 0.5
    direction: 0.5
events: []
ratios:
  drift_mean_over_max_thrust: 0.22
  drift_peak_over_max_thrust: 0.34
