#!/bin/sh
# Make models/cart_ppo.zip with rover-harness's own trainer (run from the repository root, with
# the example installed: pip install -e examples/own_env). The reward "shaped" is one the env
# names (cart_env.envs.REWARDS); the env receives it as its "reward" parameter.
set -e
rover-harness train --env cart/dock-v0 --reward shaped --seed 0 --steps 49152 \
    --n-envs 4 --n-steps 256 --batch-size 256 --no-progress \
    --out examples/own_env/models/cart_ppo.zip
