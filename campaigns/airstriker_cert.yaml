# Certify a scripted Airstriker pilot on stable-retro (the one ROM stable-retro ships).
# Format: docs/campaign-format.md. Run: rover-harness run campaigns/airstriker_cert.yaml
# stable-retro allows one emulator per process: each of the 2 workers (Ray actors) runs one.
schema: 1
name: airstriker_cert
policy:
  kind: callable
  target: backends.retro.pilots:airstriker_pilot
  trust: code   # a callable is code: it runs in the sandbox (docs/campaign-format.md)
scenario:
  backend: retro/Airstriker-Genesis-v0
  params:
    actions: ["idle=", "fire=B", "fire_left=B+LEFT", "fire_right=B+RIGHT", "left=LEFT", "right=RIGHT"]
    frame_skip: 4         # one step = 4 frames = 1/15 s
    max_steps: 450        # 30 s of play at most
    noop_max: 30          # up to 2 s of no-ops at the start, drawn from each rollout's seed
    signals: ["firing: button(B) 1"]
sampling:
  rollouts: 20
  seed: 2026
specs:
  file: ../specs/airstriker.yaml
requirements:
  - rule: scores_early
    threshold: 0.5
    confidence: 0.95
  - rule: no_early_loss
    threshold: 0.5
    confidence: 0.95
execution:
  workers: 2
  rollout_timeout_s: 120
  retries: 1
  batch: 1                # one emulator per process (the backend says so; more is cut to 1)
