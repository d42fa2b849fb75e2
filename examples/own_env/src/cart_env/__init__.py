"""A 1-D cart that docks at a target: the worked example of docs/your-own-env.md."""

from cart_env.envs import CartDockEnv, make_cart

__all__ = ["CartDockEnv", "make_cart"]
