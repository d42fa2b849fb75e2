schema: 1
scenario: unit
defaults:
  bands:
    trv: {red_below: -0.2, yellow_above: -0.01}
    lrv: {red_below: -0.5, yellow_above: -0.1}
    avrv: {red_below: -0.5, yellow_above: -0.1}
  thresholds: {min_satisfaction: 0.5, edge_case_ratio: 2.0, rare_violation_rate: 0.05}
rules:
  - id: slow
    name: Slow
    description: speed stays below 1
    formula: G(speed < 1.0)
    signals: {speed: m/s}
