# The paper's controller (DOB-ASMC) over seeded random paths, three disturbance strengths and
# the shipped fish variants. Paths come from the any-path family (issue 9) when this install
# has it, else from `shipped_random` (random sines, spirals and cloverleaves inside the
# envelope, fish_system.campaign.shipped_random_path); variants are `default` plus every file
# in src/fish_plant/data/variants/ when that folder exists.
name: robustness
description: >-
  DOB-ASMC over 200 seeded random paths x disturbance strengths 0.5 / 1 / 1.5 of the sine
  scenario's wave and current x the shipped fish variants, each as long as the sine scenario.
duration: null          # the base scenario's own (acquisition start, then the scored reference clock)
axes:
  paths: {family: any_path, fallback: shipped_random, count: 200, seed: 2026, base: sine}
  controllers: [dob_asmc]
  variants: shipped
  disturbances: {classes: [scenario], strengths: [0.5, 1.0, 1.5]}
  seeds: [0]
randomize:
  wave_phase: false
  current_rotation_deg: 180.0   # the current from any direction (one draw per path and seed)
keep: {bags: failures, sample: 0, worst: 5, max_bags: 200}  # ~11 MB a bag: the worst 200 failures
success: {rms_fraction_of_body: 0.03}
