"""The cart's certification as part of the team's own test suite.

Run with the example installed (``pip install -e examples/own_env``):
``pytest examples/own_env/tests`` (``--rover-executor inprocess`` to run without Ray).
"""


def test_the_controller_is_certified(rover):
    result = rover.certify("../campaigns/cart_callable.yaml")
    rover.assert_outcome(result, "certified")
    rover.assert_satisfaction(result, "no_wall_contact", at_least=0.9)
    rover.assert_satisfaction(result, "speed_limit", at_least=0.9, bound="point")
    assert result.outcomes["docked"] == result.planned  # the env's own outcome name


def test_the_ppo_policy_keeps_off_the_walls(rover):
    result = rover.certify("../campaigns/cart_sb3.yaml")
    rover.assert_satisfaction(result, "no_wall_contact", at_least=0.8, confidence=0.9)
