"""SG2013 eq. (6) cost (spec F.1); lower is better, NaN is worst."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from reflex_mjx import cost

F32 = jnp.float32


def _total(fell=False, t_walk=20.0, steady=True, d_steady=0.02, v_avg=(1.3, 0.0),
           energy=8000.0, distance=26.0, mass=80.0, cfg=cost.CostConfig()):
    j, terms = cost.total(jnp.asarray(fell), F32(t_walk), jnp.asarray(steady), F32(d_steady),
                          jnp.asarray(v_avg, F32), F32(energy), F32(distance), mass, cfg)
    return float(j), {k: float(v) for k, v in terms.items()}


@pytest.mark.parametrize("t_walk", [0.0, 3.5, 19.0])
def test_fall_branch(t_walk):
    j, _ = _total(fell=True, t_walk=t_walk, steady=True)  # falling overrides steady
    assert j == pytest.approx(2 * 100.0 - t_walk, rel=1e-6)


@pytest.mark.parametrize("d", [0.04, 0.5, 3.0])
def test_non_steady_branch(d):
    j, _ = _total(steady=False, d_steady=d)
    assert j == pytest.approx(100.0 + d, rel=1e-6)


def test_steady_branch():
    v = (1.1, 0.15)
    j, terms = _total(v_avg=v, energy=8000.0, distance=26.0)
    c_e = 8000.0 / (80.0 * 26.0)
    v_err = math.hypot(1.1 - 1.3, 0.15)
    assert terms["cot"] == pytest.approx(c_e, rel=1e-5)
    assert terms["v_err"] == pytest.approx(v_err, rel=1e-5)
    assert j == pytest.approx(10.0 * v_err + c_e, rel=1e-5)


def test_branches_are_ordered():
    """Any steady walker beats any unsteady one, which beats any fall."""
    steady, _ = _total(v_avg=(0.0, 0.0), energy=3e4, distance=5.0)  # a poor steady gait
    unsteady, _ = _total(steady=False, d_steady=0.5)
    fall, _ = _total(fell=True, t_walk=19.9)
    assert steady < unsteady < fall


@pytest.mark.parametrize("bad", ["energy", "d_steady", "v_avg", "t_walk"])
def test_nan_is_worst(bad):
    kw = {"energy": math.nan} if bad == "energy" else {}
    if bad == "d_steady":
        kw = {"steady": False, "d_steady": math.nan}
    if bad == "v_avg":
        kw = {"v_avg": (math.nan, 0.0)}
    if bad == "t_walk":
        kw = {"fell": True, "t_walk": math.nan}
    j, _ = _total(**kw)
    assert j == 200.0
    j_inf, _ = _total(steady=False, d_steady=math.inf)
    assert j_inf == 200.0


def test_cost_of_transport_guard_and_config():
    assert float(cost.cost_of_transport(F32(100.0), 80.0, F32(0.0))) == pytest.approx(
        100.0 / (80.0 * 0.1))
    cfg = cost.CostConfig(c1=2.0, c2=0.5, c_l=50.0, v_target=(1.0, 0.0))
    j, _ = _total(v_avg=(1.5, 0.0), energy=1600.0, distance=10.0, cfg=cfg)
    assert j == pytest.approx(2.0 * 0.5 + 0.5 * 2.0, rel=1e-5)
    j, _ = _total(fell=True, t_walk=4.0, cfg=cfg)
    assert j == pytest.approx(96.0)


def test_vmap_over_a_population():
    fell = jnp.array([True, False, False])
    steady = jnp.array([False, False, True])
    f = jax.vmap(lambda fl, st, d: cost.total(fl, F32(2.0), st, d, jnp.array([1.3, 0.0]),
                                              F32(800.0), F32(10.0), 80.0)[0])
    j = np.asarray(f(fell, steady, jnp.array([0.1, 0.2, jnp.nan])))
    np.testing.assert_allclose(j, [198.0, 100.2, 1.0], rtol=1e-5)


def test_gradient_is_finite_at_the_target_speed():
    def j(v):
        return cost.total(jnp.asarray(False), F32(5.0), jnp.asarray(True), F32(0.0), v,
                          F32(800.0), F32(10.0), 80.0)[0]

    g = np.asarray(jax.grad(j)(jnp.array([1.3, 0.0], F32)))
    assert np.all(np.isfinite(g))


def test_progress_fall_measure():
    cfg = cost.CostConfig(fall_measure="progress")

    def j(disp, t_walk=5.0):
        return float(cost.total(jnp.asarray(True), F32(t_walk), jnp.asarray(False), F32(0.1),
                                jnp.zeros(2, F32), F32(0.0), F32(1.0), 80.0, cfg,
                                displacement=jnp.asarray(disp, F32))[0])

    assert j((1.3, 0.5)) == pytest.approx(200.0 - 1.0, rel=1e-6)  # 1.3 m at 1.3 m/s
    assert j((-2.0, 0.0)) == pytest.approx(200.0)  # walking backwards earns nothing
    assert j((100.0, 0.0)) == pytest.approx(200.0 - 5.0)  # at most t_walk
    with pytest.raises(ValueError, match="fall_measure"):
        cost.total(jnp.asarray(True), F32(1.0), jnp.asarray(False), F32(0.1), jnp.zeros(2),
                   F32(0.0), F32(1.0), 80.0, cost.CostConfig(fall_measure="bogus"))


def test_shaping_rates_and_penalty():
    cfg = cost.CostConfig(w_grf=10.0, grf_max_bw=1.3, w_stop=0.5, w_width=200.0,
                          min_width=0.05, w_trunk=2.0)
    bw = 80.0 * 9.81
    r = cost.shaping_rates(jnp.array([2.0 * bw, 0.5 * bw]), jnp.array([3.0, 1.0]),
                           jnp.asarray(0.01), jnp.array([0.5, 1.0]), bw, cfg)
    np.testing.assert_allclose(np.asarray(r), [0.7, 4.0, 0.04, 1.25, 0.0, 0.0, 0.0], rtol=1e-5)
    pen = cost.shaping_penalty(r * 10.0, jnp.asarray(10.0), cfg)  # constant rates
    assert float(pen) == pytest.approx(7.0 + 2.0 + 8.0 + 2.5, rel=1e-5)
    capped = cost.shaping_penalty(r * 1e4, jnp.asarray(10.0), cfg)
    assert float(capped) == pytest.approx(cfg.shaping_cap)
    assert cost.shaping_enabled(cfg) and not cost.shaping_enabled(cost.CostConfig())


def test_width_shaping_upper_bound():
    """cost.max_width adds the lateral ankle gap above it to the width rate (0: off,
    the default); inside [min_width, max_width] the rate is 0; a bound below
    min_width is one clear error."""
    bw = 80.0 * 9.81
    args = (jnp.array([bw, bw]), jnp.zeros(4))
    for max_w, gap, want in [(0.0, 0.20, 0.0), (0.15, 0.20, 0.05), (0.15, 0.10, 0.0),
                             (0.15, 0.01, 0.04)]:
        cfg = cost.CostConfig(w_width=100.0, min_width=0.05, max_width=max_w)
        r = cost.shaping_rates(*args, jnp.asarray(gap), jnp.zeros(2), bw, cfg)
        assert float(r[2]) == pytest.approx(want, abs=1e-6), (max_w, gap)
    with pytest.raises(ValueError, match="max_width"):
        cost.shaping_rates(*args, jnp.asarray(0.1), jnp.zeros(2), bw,
                           cost.CostConfig(min_width=0.05, max_width=0.04))


@pytest.mark.parametrize("term, opts, angle_kw, counted", [
    ("ankle", {"w_ankle": 3.0, "ankle_swing_max": 0.1}, "dorsiflexion", "swing"),
    ("knee", {"w_knee": 3.0, "knee_stance_max": 0.1}, "knee_flexion", "stance"),
])
def test_angle_shaping_counts_the_angle_above_its_bound(term, opts, angle_kw, counted):
    """ankle: swing dorsiflexion above ankle_swing_max; knee: stance knee flexion above
    knee_stance_max; each rate is 0 below its bound, on the other legs and without its
    angle."""
    cfg = cost.CostConfig(**opts)
    i = cost.SHAPING_TERMS.index(term)
    bw = 80.0 * 9.81
    args = (jnp.array([bw, 0.0]), jnp.zeros(4), jnp.asarray(0.1), jnp.zeros(2), bw, cfg)
    # the leg the term counts at 0.35 rad (0.25 over), the other one at 0.5 rad
    legs = jnp.array([0.0, 1.0]) if counted == "swing" else jnp.array([1.0, 0.0])
    r = cost.shaping_rates(*args, swing=legs, **{angle_kw: jnp.array([0.5, 0.35])})
    assert float(r[i]) == pytest.approx(0.25, rel=1e-6)
    # below the bound (or the other way) on the counted legs: nothing
    r = cost.shaping_rates(*args, swing=jnp.full(2, 1.0 if counted == "swing" else 0.0),
                           **{angle_kw: jnp.array([-0.3, 0.05])})
    assert float(r[i]) == 0.0
    assert float(cost.shaping_rates(*args, swing=legs)[i]) == 0.0
    assert cost.shaping_enabled(cfg)
    pen = cost.shaping_penalty(jnp.zeros(7).at[i].set(0.25 * 4.0), jnp.asarray(4.0), cfg)
    assert float(pen) == pytest.approx(0.75, rel=1e-6)


def test_human_vgrf_series_follows_the_human_stance_curve():
    """The sine series is the Fukuchi stance vGRF within 0.05 BW, 0 at touchdown and
    toe-off, and 0 outside the stance."""
    from reflex_mjx import human

    g = human.stance_grf(101)
    h = np.asarray(cost.human_vgrf(jnp.asarray(g["pct"] / 100.0)))
    assert np.max(np.abs(h - g["fz"])) < 0.05
    assert np.corrcoef(h, g["fz"])[0, 1] > 0.995
    np.testing.assert_allclose(np.asarray(cost.human_vgrf(jnp.array([0.0, 1.0, 1.3, -0.2]))),
                               0.0, atol=1e-6)


def test_vgrf_shaping_tracks_the_human_curve_on_loaded_feet():
    cfg = cost.CostConfig(w_vgrf=2.0, vgrf_stance_s=0.6)
    bw = 80.0 * 9.81
    t = jnp.array([0.45, 0.15])  # 75 % and 25 % of the stretched stance
    human_bw = cost.human_vgrf(t / 0.6)
    args = (jnp.zeros(4), jnp.asarray(0.1), jnp.zeros(2), bw, cfg)
    # both feet loaded with exactly the human force: nothing
    r = cost.shaping_rates(human_bw * bw, *args, swing=jnp.zeros(2), stance_time=t)
    assert float(r[5]) == pytest.approx(0.0, abs=1e-8)
    # left 0.3 BW over it, right in swing (not counted)
    r = cost.shaping_rates((human_bw + jnp.array([0.3, 0.5])) * bw, *args,
                           swing=jnp.array([0.0, 1.0]), stance_time=t)
    assert float(r[5]) == pytest.approx(0.09, rel=1e-4)
    # a foot still loaded after the stretched stance: the whole force counts
    r = cost.shaping_rates(jnp.array([0.5 * bw, 0.0]), *args, swing=jnp.array([0.0, 1.0]),
                           stance_time=jnp.array([0.7, 0.0]))
    assert float(r[5]) == pytest.approx(0.25, rel=1e-5)
    # without the stance times the term is off
    assert float(cost.shaping_rates(jnp.array([bw, bw]), *args)[5]) == 0.0
    assert cost.shaping_enabled(cfg)
    pen = cost.shaping_penalty(jnp.array([0, 0, 0, 0, 0, 0.09 * 4.0, 0]), jnp.asarray(4.0), cfg)
    assert float(pen) == pytest.approx(0.18, rel=1e-5)


def test_vgrf_late_gain_weights_only_the_late_stance():
    """vgrf_late_gain multiplies the squared error of feet at tau >= vgrf_late_from and
    leaves earlier feet (and the default, gain 1) as they were."""
    bw = 80.0 * 9.81
    t = jnp.array([0.45, 0.15])  # tau 0.75 and 0.25 of a 0.6 s stance
    fz = (cost.human_vgrf(t / 0.6) + jnp.array([0.2, 0.3])) * bw
    kw = dict(swing=jnp.zeros(2), stance_time=t)
    args = (jnp.zeros(4), jnp.asarray(0.1), jnp.zeros(2), bw)
    base = cost.CostConfig(w_vgrf=1.0, vgrf_stance_s=0.6)
    r1 = float(cost.shaping_rates(fz, *args, base, **kw)[5])
    assert r1 == pytest.approx(0.04 + 0.09, rel=1e-4)
    late = cost.CostConfig(w_vgrf=1.0, vgrf_stance_s=0.6, vgrf_late_gain=5.0)
    assert float(cost.shaping_rates(fz, *args, late, **kw)[5]) == pytest.approx(
        5 * 0.04 + 0.09, rel=1e-4)
    # from tau 0.2 on both feet count 5 times
    early = cost.CostConfig(w_vgrf=1.0, vgrf_stance_s=0.6, vgrf_late_gain=5.0,
                            vgrf_late_from=0.2)
    assert float(cost.shaping_rates(fz, *args, early, **kw)[5]) == pytest.approx(
        5 * 0.13, rel=1e-4)
    with pytest.raises(ValueError, match="vgrf_late"):
        cost.shaping_rates(fz, *args, cost.CostConfig(vgrf_late_gain=-1.0), **kw)


@pytest.mark.parametrize("fell,steady,expect", [(True, False, 200.0 - 10.0),
                                                (False, False, 100.0 + 0.5 + 3.0),
                                                (False, True, None)])
def test_shaping_adds_to_walking_branches_only(fell, steady, expect):
    args = (jnp.asarray(fell), F32(10.0), jnp.asarray(steady), F32(0.5),
            jnp.asarray((1.3, 0.0), F32), F32(8000.0), F32(26.0), 80.0, cost.CostConfig())
    j0, _ = cost.total(*args)
    j, terms = cost.total(*args, shaping=F32(3.0))
    if expect is not None:
        assert float(j) == pytest.approx(expect, rel=1e-6)
    else:
        assert float(j) == pytest.approx(float(j0) + 3.0, rel=1e-6)


def test_shaping_on_the_steady_branch_only():
    cfg = cost.CostConfig(shaping_branches="steady")
    args = (jnp.asarray(False), F32(10.0), jnp.asarray(False), F32(0.5),
            jnp.asarray((1.3, 0.0), F32), F32(8000.0), F32(26.0), 80.0, cfg)
    j, _ = cost.total(*args, shaping=F32(3.0))
    assert float(j) == pytest.approx(100.5, rel=1e-6)
    with pytest.raises(ValueError, match="shaping_branches"):
        cost.total(*args[:-1], cost.CostConfig(shaping_branches="x"), shaping=F32(3.0))


def test_cadence_band_term():
    """0 inside [cadence_min, cadence_max], w_cadence per step/min outside, on the
    steady branch alone; a bad band is one clear error."""
    cfg = cost.CostConfig(w_cadence=2.0, cadence_min=100.0, cadence_max=120.0)
    for n, t, want in [(36, 20.0, 0.0), (40, 20.0, 0.0), (42, 20.0, 2.0 * 6.0),
                       (30, 20.0, 2.0 * 10.0)]:
        pen, cad = cost.cadence_penalty(F32(n), F32(t), cfg)
        assert float(cad) == pytest.approx(60.0 * n / t, rel=1e-6)
        assert float(pen) == pytest.approx(want, rel=1e-5, abs=1e-6)
    pen = F32(12.0)
    args = (F32(20.0), jnp.asarray(True), F32(0.02), jnp.asarray((1.3, 0.0), F32),
            F32(8000.0), F32(26.0), 80.0, cfg)
    plain, _ = cost.total(jnp.asarray(False), *args)
    with_pen, _ = cost.total(jnp.asarray(False), *args, cadence_pen=pen)
    assert float(with_pen) == pytest.approx(float(plain) + 12.0, rel=1e-6)
    fall_args = (F32(10.0),) + args[1:]
    fell, _ = cost.total(jnp.asarray(True), *fall_args)
    fell_pen, _ = cost.total(jnp.asarray(True), *fall_args, cadence_pen=pen)
    assert float(fell_pen) == float(fell)
    with pytest.raises(ValueError, match="cadence"):
        cost.cadence_penalty(F32(40), F32(20.0), cost.CostConfig(w_cadence=1.0,
                                                                  cadence_min=130.0))


def test_summary_json_carries_the_whole_walk_cadence_when_the_term_is_on():
    """summary.json gets the cadence band term's whole-walk cadence only when the
    rollout summary has it (cost.w_cadence on); the other keys are unchanged."""
    from reflex_mjx import api

    out = {"fell": np.asarray(False), "t_walk": F32(20.0), "distance_m": np.zeros(2),
           "speed_mps": np.zeros(2), "steady": np.asarray(True),
           "n_steady_steps": np.asarray(6), "n_strikes": np.asarray(40),
           "d_steady": F32(0.01), "cost": F32(30.0), "energy_J": F32(8000.0),
           "cot": F32(6.0), "v_avg": np.zeros(2)}
    plain = api.summary_to_json(out, 20.0, 40000, 0.0005, 1.0)
    assert "cadence_whole_walk_spm" not in plain
    with_term = api.summary_to_json({**out, "cadence_spm": F32(120.0)}, 20.0, 40000,
                                    0.0005, 1.0)
    assert with_term.pop("cadence_whole_walk_spm") == pytest.approx(120.0)
    assert with_term == plain
