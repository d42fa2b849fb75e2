# Certify the hand-written controller (a callable policy) on the cart env.
# Run (with the example installed, pip install -e examples/own_env):
#   rover-harness run examples/own_env/campaigns/cart_callable.yaml
schema: 1
name: cart_callable
policy:
  kind: callable
  target: cart_env.policies:brake_to_target   # imported from the installed package
  trust: code                                  # a callable is code: it runs in the sandbox
scenario:
  backend: cart/dock-v0          # the entry point of examples/own_env/pyproject.toml
  params: {wall: 2.0, max_steps: 200}
sampling:
  rollouts: 40
  seed: 7
  vary:                          # reach the env as reset(seed=..., options={start:, target:})
    start: {uniform: [-1.4, 1.4]}
    target: {uniform: [-1.0, 1.0]}
specs:
  file: ../specs/cart.yaml
requirements:
  - {rule: no_wall_contact, threshold: 0.9, confidence: 0.95}
  - {rule: docks_in_time, threshold: 0.9, confidence: 0.95}
execution: {workers: 1, batch: 8}
