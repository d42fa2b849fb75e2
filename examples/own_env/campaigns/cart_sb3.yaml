# Certify a small PPO policy (models/cart_ppo.zip, trained by `rover-harness train`, see
# docs/your-own-env.md) on the cart env, named here by its factory instead of its entry point.
schema: 1
name: cart_sb3
policy:
  kind: sb3
  algo: PPO
  path: ../models/cart_ppo.zip
scenario:
  backend: cart_env.envs:make_cart
  params: {wall: 2.0, max_steps: 200}
sampling:
  rollouts: 40
  seed: 7
  vary:
    start: {uniform: [-1.4, 1.4]}
    target: {uniform: [-1.0, 1.0]}
specs:
  file: ../specs/cart.yaml
requirements:
  - {rule: no_wall_contact, threshold: 0.8, confidence: 0.9}
execution: {workers: 1, batch: 8}
