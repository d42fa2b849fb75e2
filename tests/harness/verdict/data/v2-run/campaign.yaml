schema: 1
name: unit-cert
policy: {kind: torchscript, path: policy.pt}
scenario: {backend: unit/slow, params: {}}
sampling: {rollouts: 6, seed: 7}
specs: {file: rules.yaml}
requirements:
  - {rule: slow, min_satisfaction: 0.5, confidence: 0.9}
