"""The kart campaigns and the shipped kart checkpoints on the PyBullet circuit."""

from __future__ import annotations

from pathlib import Path

import pytest

from harness.campaign import load_campaign
from harness.certification import run_campaign
from harness.execution import InProcessExecutor
from harness.verdict._keys import generate_keypair

pytestmark = [pytest.mark.train, pytest.mark.pybullet]

ROOT = Path(__file__).resolve().parents[3]
PRE, POST = ROOT / "models" / "kart_pre.zip", ROOT / "models" / "kart_post.zip"


@pytest.mark.parametrize("name", ["kart_cert.yaml", "kart_cert_post.yaml"])
def test_kart_campaigns_run(name: str, tmp_path: Path) -> None:
    campaign = load_campaign(ROOT / "campaigns" / name, overrides=("sampling.rollouts=3",))
    key = generate_keypair(tmp_path / "keys").private_path
    result = run_campaign(campaign, executor=InProcessExecutor(), out_dir=tmp_path / "run", key=key)
    assert result.completed == 3
    assert set(result.metrics.rules) == {
        "global_speed_limit",
        "stay_on_track",
        "wait_to_accelerate",
    }


def test_the_pre_driver_cuts_the_hairpin_over_the_dirt_and_the_post_reward_stops_it() -> None:
    """docs/reproduction.md: pre's off-road steps are mostly the hairpin's inside; the post
    reward's up R_road cuts them by far, but no cut lasts the 60 steps Stay on Track allows."""
    from backends.pybullet import make_kart_env
    from harness.policy import load_policy

    env = make_kart_env({})
    off: dict[str, list[int]] = {}
    try:
        for label, path in (("pre", PRE), ("post", POST)):
            policy = load_policy("sb3", path, algo="PPO", deterministic=False)
            off[label] = []
            for seed in range(1000, 1008):
                policy.reset(seed)
                obs, _ = env.reset(seed=seed)
                run = longest = hairpin = total = 0
                done = False
                while not done:
                    obs, _, term, trunc, info = env.step(int(policy.predict(obs[None])[0]))
                    s, done = info["signals"], term or trunc
                    run = run + 1 if s["off_track"] else 0
                    longest = max(longest, run)
                    total += int(s["off_track"])
                    hairpin += int(s["off_track"] and 0.65 < s["progress"] < 0.75)
                off[label] += [total, hairpin, longest]
    finally:
        env.close()
    pre_total, pre_hairpin = sum(off["pre"][0::3]), sum(off["pre"][1::3])
    assert pre_hairpin > 0.6 * pre_total
    assert sum(off["post"][0::3]) < 0.5 * pre_total
    assert max(off["pre"][2::3] + off["post"][2::3]) <= 60
