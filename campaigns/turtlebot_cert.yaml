# Certify the pre-verification TurtleBot3 policy (paper: "Mobile Robot Navigation").
# Format: docs/campaign-format.md. Run: rover-harness run campaigns/turtlebot_cert.yaml
schema: 1
name: turtlebot_cert
policy:
  kind: sb3
  algo: PPO
  path: ../models/turtlebot3_pre.zip
  deterministic: true
scenario:
  backend: pybullet/turtlebot3-nav
  params:
    layout: stage2        # walls + four cylinders at (+-1, +-1)
    max_steps: 800        # the paper's 800-step budget
sampling:
  rollouts: 100
  seed: 2026
  strategy: random
  # Each rollout's seed draws its goal from the free cells of the arena (the backend's goal
  # grid), as in the paper's setup: the robot starts at the centre facing +x, goals vary. The
  # policies were trained that way; a varied start heading (sampling.vary.start_yaw) is a
  # different, harder scenario.
specs:
  file: ../specs/turtlebot3.yaml
requirements:
  - rule: timed_completion
    threshold: 0.5
    confidence: 0.95
  - rule: dont_linger_near_obstacle
    threshold: 0.5
    confidence: 0.95
  # Not a paper rule: no certificate for navigation without it. The post policy collides in
  # 12 of these 100 rollouts (lower bound 0.813 at 95 %), so 0.8 is the most it meets here.
  - rule: no_collision
    threshold: 0.8
    confidence: 0.95
execution:
  workers: 2
  rollout_timeout_s: 60
  retries: 2
  batch: 10               # robots per worker, one batched policy call per step
