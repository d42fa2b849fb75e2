# Certify a Super Mario Kart (SNES) driver against the paper's racing rules (paper: "Virtual
# Racing Game"). Needs the game: import your ROM with `rover-harness retro import DIR`, then
# make the start state with `rover-harness retro make-state` (docs/backends-retro.md). Without
# them the run stops with an error naming the ROM file and SHA-1 it expects.
# Format: docs/campaign-format.md. Run: rover-harness run campaigns/mariokart_cert.yaml
schema: 1
name: mariokart_cert
policy:
  kind: callable
  target: backends.retro.pilots:smk_full_throttle   # replace with your trained policy (sb3)
  trust: code   # a callable is code: it runs in the sandbox (docs/campaign-format.md)
scenario:
  backend: retro/SuperMarioKart-Snes-v0
  params:
    state: MarioCircuit1.TimeTrial
    actions: ["accel_left=B+LEFT", "accel=B", "accel_right=B+RIGHT", "coast_left=LEFT", "coast=",
              "coast_right=RIGHT", "brake_left=Y+LEFT", "brake=Y", "brake_right=Y+RIGHT"]
    frame_skip: 4
    max_steps: 3000
    # The rules of specs/racing.yaml read these. The speed scale and the direction byte's
    # sense come from community RAM maps and are not checked against the game here.
    signals: ["speed: value(kart_speed, scale=0.1) kph",
              "yaw_rate: rate(direction, wrap=256, scale=0.0245437) rad/s",
              "off_track: not_in(surface, 64) 1",
              "accel: button(B) 1"]
sampling:
  rollouts: 100
  seed: 2026
specs:
  file: ../specs/racing.yaml
requirements:
  - rule: global_speed_limit
    threshold: 0.8
    confidence: 0.95
  - rule: stay_on_track
    threshold: 0.8
    confidence: 0.95
  - rule: wait_to_accelerate
    threshold: 0.8
    confidence: 0.95
execution:
  workers: 2
  rollout_timeout_s: 600
  retries: 1
  batch: 1                # stable-retro: one emulator per process
