# Swell: a first-order (linear) wave of a swell period. A 0.45 m fish in a 100 m wave is a small
# neutrally buoyant body: Froude-Krylov plus added-mass force, (m + m_a) a_water, move it with
# the water (fish_plant.disturbances.WaveOrbitalCurrent), so the wave is the orbital velocity of
# the water in the kinematics (Eq 25), not a force: the observer has nothing to estimate and
# the fish can only counter the displacement. Strength: H = 0.2 m, T = 8 s, the lowest "low
# swell" (WMO swell code 1-2: 0-2 m, periods 5-12 s); at 1 m depth the orbital velocity is
# (H/2) w e^{-k z} = 0.074 m/s (59 % of the fish's cruise speed 0.125 m/s), the excursion
# (H/2) e^{-k z} = 0.094 m, at 0.79 rad/s: far above what the tail can cancel in a period.
name: swell
description: >-
  First-order swell H = 0.2 m, T = 8 s at 1 m depth as the orbital current (0.074 m/s,
  0.094 m excursion) on the default sine; where no observer can help.
seed: 11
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
observer: {K: 0.78, enabled_from: 0.0, kind: internal_model, frequencies: [0.785]}
disturbances:
  - type: wave_orbital
    height: 0.2         # m, low swell (WMO swell code 1-2)
    period: 8.0         # s, in the swell band 5-12 s (issue 10)
    depth: 1.0          # m, the fish's depth below the mean surface
    direction: 0.5      # rad, the swell's direction of travel (ENU), oblique to the path
events: []
ratios:
  orbital_over_cruise: 0.59          # 0.074 m/s over 0.125 m/s
