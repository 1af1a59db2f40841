# The paper's comparison (Figs. 12-14) as a campaign: every controller of the registry on the
# shipped paper scenarios, 20 seeds each. The paper's disturbances are deterministic (a wave
# force of fixed phase and a constant current), so a seed draws the wave's phase and turns the
# cross current by up to +-30 degrees (`randomize`), besides seeding any random component.
# `offshore` (issue 10) is flown when this install ships it, else left out with a note.
name: paper
description: >-
  Every controller x sine / spiral / cloverleaf / offshore x 20 seeds (wave phase and current
  direction drawn per seed); success = tracking RMS (t >= 5 s) <= 3 % of the body length.
duration: null          # each scenario's own (acquisition start, then the scored reference clock)
axes:
  scenarios: [sine, spiral, cloverleaf, {scenario: offshore, optional: true}]
  controllers: all
  variants: [default]
  disturbances: {classes: [scenario], strengths: [1.0]}
  seeds: 20
randomize:
  wave_phase: true            # uniform in [0, 2 pi): where in the wave the run starts
  current_rotation_deg: 30.0  # the cross current turned by up to +-30 degrees
  initial_offset: [0.0, 0.0, 0.0]
keep: {bags: failures, sample: 0, worst: 5}
success: {rms_fraction_of_body: 0.03}   # issue 13: 3 % of 0.45 m = 13.5 mm
