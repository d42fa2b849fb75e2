# Rules for the Airstriker (Genesis) shooter: the one ROM stable-retro ships, used to certify
# the retro backend end to end. Format: docs/rule-files.md. Signals are the game's RAM
# variables (stable-retro's data.json: lives, score, gameover) read every step of 4 frames
# (1/15 s); time is in samples.
schema: 1
scenario: airstriker
description: >
  A pilot flying Airstriker's first level: it keeps its lives at the start and scores early.

defaults:
  weight: 1.0
  time_unit: samples
  bands:
    trv: {red_below: -1.0, yellow_above: 0.0}
    lrv: {red_below: -2.0, yellow_above: -1.0}
    avrv: {red_below: -2.0, yellow_above: -1.0}
  thresholds:
    recommend_improvement_below: 0.5
    edge_case_ratio: 2.0
    rare_violation_rate: 0.05

rules:
  - id: no_early_loss
    name: No Early Loss
    description: The pilot loses no life in the first 10 s (150 steps); it starts with 3.
    formula: G[0:150](lives > 2.5)
    signals: {lives: "1"}

  - id: scores_early
    name: Scores Early
    description: The pilot scores within 30 s (450 steps).
    formula: F[0:450](score > 0)
    signals: {score: "1"}
