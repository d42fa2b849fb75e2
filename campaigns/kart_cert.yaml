# Certify the pre-verification kart policy on the racing circuit (paper: "Virtual Racing Game",
# reproduced without a ROM on pybullet/kart-circuit). Format: docs/campaign-format.md.
# Run: rover-harness run campaigns/kart_cert.yaml
schema: 1
name: kart_cert
policy:
  kind: sb3
  algo: PPO
  path: ../models/kart_pre.zip
  deterministic: false    # the paper's racing policy is probabilistic: each rollout samples
scenario:
  backend: pybullet/kart-circuit
  params:
    layout: mario-circuit-1
    laps: 1               # one full loop, as the paper trained and evaluated
    max_steps: 900        # 90 s at 0.1 s per step
sampling:
  rollouts: 100
  seed: 2026
  # Each rollout's seed samples the policy's actions and jitters the start (up to 2 m to the
  # side of the centre line, 0.1 rad of heading): "fixed conditions" up to a grid slot.
specs:
  file: ../specs/racing.yaml
requirements:
  - rule: global_speed_limit
    threshold: 0.7
    confidence: 0.95
  - rule: stay_on_track
    threshold: 0.7
    confidence: 0.95
  - rule: wait_to_accelerate
    threshold: 0.7
    confidence: 0.95
execution:
  workers: 2
  rollout_timeout_s: 120
  retries: 2
  batch: 10               # karts per worker (10 single envs), one batched policy call per step
