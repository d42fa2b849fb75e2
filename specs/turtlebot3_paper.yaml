# The paper's three TurtleBot3 rules ("Mobile Robot Navigation"), exactly as it states them: the
# reproduction (experiments/paper.json, docs/reproduction.md) uses this file so its tables are the
# paper's. specs/turtlebot3.yaml adds no_collision, which the shipped campaigns require.
# Format: docs/rule-files.md. Signals are the ones the PyBullet backend and the example traces
# record; time is in samples (one control step of the policy) as in the paper.
schema: 1
scenario: turtlebot3-nav
description: >
  Goal navigation with a black-box policy on a TurtleBot3 Burger: smooth turning, finishing
  on time and not lingering near obstacles.

defaults:
  weight: 1.0
  time_unit: samples
  # The paper's TurtleBot footnote: TRV red < -0.2, orange [-0.2, -0.01], yellow > -0.01;
  # LRV and AVRV red < -0.5, orange [-0.5, -0.1], yellow > -0.1. The TRV band classifies the
  # per-trace mean robustness (the number the paper's tables print as TRV).
  bands:
    trv: {red_below: -0.2, yellow_above: -0.01}
    lrv: {red_below: -0.5, yellow_above: -0.1}
    avrv: {red_below: -0.5, yellow_above: -0.1}
  thresholds:
    recommend_improvement_below: 0.5  # observed rate below: frequent -> policy improvement
    edge_case_ratio: 2.0      # LRV <= 2 x AVRV reads as "LRV << AVRV"
    rare_violation_rate: 0.05 # at most 5% of traces violate -> violations are rare

rules:
  - id: no_sharp_turns
    name: No Sharp Turns
    description: >
      The robot must avoid long, sharp turns to limit wheel wear: after turning faster than
      0.2 rad/s it must, within 50 steps, turn gently (<= 0.2 rad/s) for 5 steps in a row.
    formula: G((abs(yaw_rate) > 0.2) -> F[0:50] G[0:5] (abs(yaw_rate) <= 0.2))
    weight: 1.0
    signals: {yaw_rate: rad/s}

  - id: timed_completion
    name: Timed Completion
    description: >
      The robot must reach the goal within 800 steps. The paper tests goal_reached = True;
      this uses the quantity behind it, the distance to the goal against the 0.20 m success
      radius, so the robustness is a margin in metres (negative: how far it stayed away).
    formula: F[0:800] (goal_dist <= 0.2)
    weight: 1.0
    signals: {goal_dist: m}

  - id: dont_linger_near_obstacle
    name: Don't Linger Near an Obstacle
    description: >
      If the robot comes within 0.5 m of an obstacle it must be 0.5 m away again within 50
      steps.
    formula: G((obstacle_dist < 0.5) -> F[0:50] (obstacle_dist >= 0.5))
    weight: 1.0
    signals: {obstacle_dist: m}
