"""The search space and the optimisers: unit-cube mapping, reproducibility, convergence."""

from __future__ import annotations

import numpy as np
import pytest

from harness.campaign import Choice, Grid, Uniform
from harness.errors import CampaignError
from harness.falsify import METHODS, SearchSpace, make_optimiser


def test_every_distribution_maps_from_the_unit_cube() -> None:
    space = SearchSpace.of(
        {
            "yaw": Uniform(uniform=(-2.0, 2.0)),
            "goal": Uniform(uniform=((0.0, -1.0), (1.0, 1.0))),
            "layout": Choice(choice=("empty", "stage2")),
            "n": Grid(grid=(1, 2, 3)),
        }
    )
    assert space.dims == 5
    # sorted order: goal (2), layout (1), n (1), yaw (1)
    got = space.params(np.array([0.5, 0.25, 0.9, 0.0, 1.0]))
    assert got == {"goal": (0.5, -0.5), "layout": "stage2", "n": 1, "yaw": 2.0}
    assert space.params(np.array([2.0, -1.0, 0.0, 0.99, 0.5]))["goal"] == (1.0, -1.0)  # clipped


def test_a_campaign_that_varies_nothing_has_nothing_to_search() -> None:
    with pytest.raises(CampaignError, match=r"sampling\.vary"):
        SearchSpace.of({})


@pytest.mark.parametrize("method", METHODS)
def test_each_optimiser_is_reproducible_from_its_seed(method: str) -> None:
    def trajectory() -> list[np.ndarray]:
        opt = make_optimiser(method, 2, 6, seed=11)
        out = []
        for _ in range(3):
            pts = opt.ask()
            opt.tell(pts, ((pts - 0.8) ** 2).sum(axis=1))
            out.append(pts)
        return out

    for a, b in zip(trajectory(), trajectory(), strict=True):
        assert np.array_equal(a, b)
        assert a.shape == (6, 2)
        assert (a >= 0).all()
        assert (a <= 1).all()


@pytest.mark.parametrize("method", ["cma", "cross-entropy"])
def test_the_searching_optimisers_beat_random_on_a_narrow_minimum(method: str) -> None:
    def best(name: str) -> float:
        opt = make_optimiser(name, 2, 8, seed=3)
        found = np.inf
        for _ in range(15):
            pts = opt.ask()
            values = ((pts - np.array([0.9, 0.15])) ** 2).sum(axis=1)
            opt.tell(pts, values)
            found = min(found, float(values.min()))
        return found

    assert best(method) < best("random") / 10
    assert best(method) < 1e-3


def test_a_single_parameter_is_searched_by_cma_too() -> None:
    opt = make_optimiser("cma", 1, 5, seed=1)
    for _ in range(12):
        pts = opt.ask()
        assert pts.shape == (5, 1)
        opt.tell(pts, np.abs(pts[:, 0] - 0.3))
    assert abs(float(opt.ask().mean()) - 0.3) < 0.05
