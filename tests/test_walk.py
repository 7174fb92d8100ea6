"""The shipped gait (slow: a 10 s rollout)."""

import pytest

from reflex_mjx import api, params


@pytest.mark.slow
def test_shipped_parameters_walk_10_s():
    path = params.ASSETS / "params" / "walk_1p3.toml"
    res = api.simulate(str(path), duration=10.0, record_every=0)
    s = res.summary
    assert not s["fell"]
    assert 1.2 <= s["speed_mps"][0] <= 1.4
    assert abs(s["speed_mps"][1]) < 0.1
    assert s["n_heel_strikes"] >= 12
