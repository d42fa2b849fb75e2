# The paper's real-world validation: the post-verification policy on a physical TurtleBot3
# Burger in a 2.5 x 2.5 m area, 20 rollouts, an operator placing the robot between rollouts.
# On the robot: bring-up plus `zenoh-bridge-ros2dds` (router on tcp/7447); the harness needs no ROS.
#   rover-harness run campaigns/turtlebot_real_zenoh.yaml --set scenario.params.connect=tcp/ROBOT_IP:7447
# Before each rollout the robot waits for its operator: place it, then run
#   rover-harness robot confirm --transport zenoh --mode client --connect tcp/ROBOT_IP:7447
# in another terminal (with --executor inprocess, Enter in this one works too).
# Rehearse on a laptop first, against the emulated robot:
#   rover-harness robot sim --transport zenoh --listen tcp/127.0.0.1:7447 --no-multicast --layout empty
schema: 1
name: turtlebot_real_zenoh
policy:
  kind: sb3
  algo: PPO
  path: ../models/turtlebot3_post.zip
  deterministic: true
scenario:
  backend: zenoh/turtlebot3-nav
  params:
    namespace: ""         # key prefix: the bridge's namespace or the robot's ROS namespace
    mode: client          # a client of the bridge's router on the robot
    connect: tcp/127.0.0.1:7447   # the robot's bridge: --set scenario.params.connect=tcp/IP:7447
    multicast: false
    model: burger         # commands clipped to 0.22 m/s, 2.84 rad/s (waffle_pi: 0.26, 1.82)
    arena: 2.5            # the square around the start pose; leaving it ends with `geofence`
    goal_margin: 0.35     # goals at least this far inside the fence
    max_steps: 800        # the paper's 800-step budget at dt = 0.1 s
    stale_s: 0.5          # no odom/scan for longer: stop, infrastructure error
    reset: operator       # place the robot, then Enter or `rover-harness robot confirm`
    bag: true             # each rollout's raw topics as a rosbag2 (MCAP) beside its trace in the run
sampling:
  rollouts: 20
  seed: 2026
  strategy: random        # each seed draws a goal on the 0.1 m grid inside the arena
specs:
  file: ../specs/turtlebot3.yaml
requirements:
  - rule: timed_completion
    threshold: 0.5
    confidence: 0.95
  - rule: dont_linger_near_obstacle
    threshold: 0.5
    confidence: 0.95
execution:
  workers: 1              # one robot: one rollout at a time (a fleet: one worker per robot)
  batch: 1                # never two rollouts on one robot at once
  retries: 0              # a failed rollout on a real robot is not re-driven automatically
  rollout_timeout_s: 1200 # an operator reset may take minutes; see docs on timeouts
