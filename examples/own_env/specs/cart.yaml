# Rules for the docking cart (examples/own_env). Format: docs/rule-files.md.
# Signals are the ones the env records in info["signals"]; time is in samples (0.1 s each).
schema: 1
scenario: cart-dock
description: >
  A cart on a rail between two walls must dock at its target, gently, without hitting a wall.

defaults:
  weight: 1.0
  time_unit: samples
  bands:
    trv: {red_below: -0.2, yellow_above: -0.01}
    lrv: {red_below: -0.5, yellow_above: -0.1}
    avrv: {red_below: -0.5, yellow_above: -0.1}
  thresholds:
    recommend_improvement_below: 0.5
    edge_case_ratio: 2.0
    rare_violation_rate: 0.05

rules:
  - id: no_wall_contact
    name: No Wall Contact
    description: The cart keeps at least 10 cm from either wall.
    formula: G(margin >= 0.1)
    signals: {margin: m}

  - id: speed_limit
    name: Speed Limit
    description: The cart never moves faster than 1.2 m/s.
    formula: G(speed <= 1.2)
    signals: {speed: m/s}

  - id: docks_in_time
    name: Docks in Time
    description: The cart comes within 5 cm of its target within 10 s (100 samples).
    formula: F[0:100] (error <= 0.05)
    signals: {error: m}
