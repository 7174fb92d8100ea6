"""Speed transitions by parameter switches at heel strikes (reflex_mjx.transition)."""

import numpy as np
import pytest

from reflex_mjx import api, params, sim, transition


def test_first_strike_finds_the_rising_load():
    fz = np.zeros((10, 2))
    fz[2:5, 0] = 100.0  # left loaded from step 2
    fz[6:, 1] = 100.0  # right from step 6
    assert transition.first_strike(fz, 10.0, 0) == 2
    assert transition.first_strike(fz, 10.0, 3) == 6
    assert transition.first_strike(fz, 10.0, 7) is None


@pytest.mark.parametrize("sched, match", [
    ([], "starts"), ([(1.0, None)], "starts"),
    ([(0.0, None), (2.0, None), (1.0, None)], "increase"),
    ([(0.0, None), (5.0, None)], "inside")])
def test_bad_schedules_are_refused(sched, match):
    with pytest.raises(ValueError, match=match):
        transition.simulate_schedule(sched, 3.0)


@pytest.mark.slow  # two compiled scans of the XLA step: about a minute here
def test_switching_to_the_same_set_walks_like_no_switch():
    """A switch to the same parameters changes nothing: the walk equals
    api.simulate's to float rounding, and the switch lands on a heel strike."""
    path = params.ASSETS / "params" / "walk_1p3.toml"
    cfg = sim.with_options(sim.SimConfig(), **params.load_sim_options(path))
    v = params.load(path)
    r = transition.simulate_schedule([(0.0, v), (0.6, v)], 1.5, cfg, segment_s=1.0)
    a = api.simulate(path, duration=1.5, cfg=cfg, record_every=20)
    np.testing.assert_allclose(r["com"][-1], a.record.com[-1], atol=1e-5)
    (ts,) = r["switch_times_s"]
    strikes = r["heel_strikes"]["left"] + r["heel_strikes"]["right"]
    assert ts >= 0.6 and min(abs(ts - h) for h in strikes) <= 0.011


def test_ramp_schedule_blends_each_switch_linearly():
    a, b, c = np.zeros(3), np.ones(3), np.full(3, 3.0)
    out = transition.ramp_schedule([(0.0, a), (10.0, b), (20.0, c)], 4, 0.5)
    assert [t for t, _ in out] == [0.0, 10.0, 10.5, 11.0, 11.5, 20.0, 20.5, 21.0, 21.5]
    np.testing.assert_allclose(out[1][1], 0.25 * b)
    np.testing.assert_allclose(out[4][1], b)  # the ramp ends on the new set itself
    np.testing.assert_allclose(out[5][1], b + 0.25 * (c - b))
    np.testing.assert_allclose(out[-1][1], c)
    same = transition.ramp_schedule([(0.0, a), (10.0, b)], 1, 0.0)
    assert len(same) == 2 and same[1][0] == 10.0


@pytest.mark.parametrize("k, every, match", [(0, 0.5, "k >= 1"), (3, 0.0, "spacing"),
                                             (30, 0.5, "runs into the next switch")])
def test_bad_ramps_are_refused(k, every, match):
    sched = [(0.0, np.zeros(2)), (10.0, np.ones(2)), (20.0, np.zeros(2))]
    with pytest.raises(ValueError, match=match):
        transition.ramp_schedule(sched, k, every)
