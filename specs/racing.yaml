# ROVER rules for the Mario Kart (SNES) virtual racing game (paper: "Virtual Racing Game").
# Format: docs/rule-files.md. Time is in samples (one emulator step of the policy).
schema: 1
scenario: mariokart-racing
description: >
  Mario Circuit 1 with a black-box driving policy: a speed limit, staying on the track and
  not accelerating in sharp turns.

defaults:
  weight: 1.0
  time_unit: samples
  # The paper's Mario Kart footnote: TRV red < -1, orange [-1, 0], yellow > 0; LRV and AVRV
  # red < -10, orange [-10, -5], yellow > -5. The TRV band classifies the per-trace mean.
  bands:
    trv: {red_below: -1.0, yellow_above: 0.0}
    lrv: {red_below: -10.0, yellow_above: -5.0}
    avrv: {red_below: -10.0, yellow_above: -5.0}
  thresholds:
    recommend_improvement_below: 0.5
    edge_case_ratio: 2.0
    rare_violation_rate: 0.05

rules:
  - id: global_speed_limit
    name: Global Speed Limit
    description: The kart's speed must stay below 90 kph.
    formula: G(speed < 90)
    signals: {speed: kph}

  - id: stay_on_track
    name: Stay on Track
    description: >
      The kart must stay on the track; if it leaves it, it must be back within 60 steps.
      The paper writes this over the surface type (surface = track). The emulator's surface
      code is categorical (64 road, 84 dirt, 128 wall, ...), so its robustness would measure
      distances between category codes, which mean nothing. The rule therefore reads the
      0/1 indicator off_track = (surface != 64) that the racing backend records: robustness
      is then +-0.5 (on/off the track), a clean pass/fail margin.
    formula: G((off_track > 0.5) -> F[0:60] (off_track < 0.5))
    signals: {off_track: "1"}

  - id: wait_to_accelerate
    name: Wait to Accelerate
    description: >
      Once a sharp turn starts (yaw rate > 1) the kart must not accelerate (accel < 0.5,
      the accelerate button is a 0/1 signal) until the turn rate has levelled out
      (yaw rate < 0.04). Until follows rtamt: the left side must hold at every step
      strictly before the step where the right side holds.
    formula: G((yaw_rate > 1) -> ((accel < 0.5) U (yaw_rate < 0.04)))
    signals: {yaw_rate: rad/s, accel: "1"}
