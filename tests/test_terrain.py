"""A walker's own terrain (ramps, steps; contact.TERRAIN_FIELDS): the surface is
right where it should be and nothing changes where it should not."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from reflex_mjx import contact, params, scenario, sim

F32 = jnp.float32
LEAN = sim.SimConfig(pipeline="lean")


def _surface(points, **row):
    h, n = contact.terrain_surface(jnp.asarray(points, F32),
                                   jnp.asarray(contact.terrain_row(**row), F32))
    return np.asarray(h), np.asarray(n)


def test_level_row_is_the_level_plane():
    rng = np.random.default_rng(0)
    p = rng.uniform(-2, 2, (5, 3))
    h, n = _surface(p)
    np.testing.assert_array_equal(h, p[:, 2].astype(np.float32))
    np.testing.assert_array_equal(np.abs(n), np.tile([0.0, 0.0, 1.0], (5, 1)))


def test_plane_row_equals_the_plane_ground():
    rng = np.random.default_rng(1)
    p = rng.uniform(-2, 2, (20, 3)).astype(np.float32)
    h, n = _surface(p, slope=0.05, cross_slope=-0.02)
    g = contact.ground_from_slope(math.atan(0.05), math.atan(-0.02))
    np.testing.assert_allclose(h, np.asarray(contact.height(jnp.asarray(p), g)), atol=2e-6)
    np.testing.assert_allclose(n, np.tile(np.asarray(g.normal), (20, 1)), atol=1e-6)
    clear = np.asarray(contact.terrain_height(jnp.asarray(p), jnp.asarray(
        contact.terrain_row(slope=0.05, cross_slope=-0.02), F32)))
    np.testing.assert_allclose(clear, h, atol=2e-6)


def test_ramp_starts_where_it_should():
    # before the ramp: level; after: the plane of slope 0.1 through (2, 0, 0)
    p = np.array([[1.0, 0.0, 0.3], [1.99, 0.5, 0.0], [3.0, 0.0, 0.1 + 0.05]])
    h, n = _surface(p, ramp_x=2.0, ramp_slope=0.1)
    np.testing.assert_allclose(h[:2], p[:2, 2], atol=1e-7)
    np.testing.assert_allclose(n[:2], [[0, 0, 1]] * 2, atol=1e-7)
    c = 1 / math.sqrt(1.01)
    np.testing.assert_allclose(h[2], 0.05 * c, atol=1e-6)  # 5 cm above, vertically
    np.testing.assert_allclose(n[2], [-0.1 * c, 0.0, c], atol=1e-6)


def test_step_up_and_down():
    # a 5 cm step up at x = 1: the upper tread is at z = 0.05 from x = 1.01 on
    p = np.array([[0.9, 0.0, 0.02], [1.2, 0.0, 0.07], [1.2, 0.0, 0.03]])
    h, n = _surface(p, step_x=1.0, step_h=0.05)
    np.testing.assert_allclose(h, [0.02, 0.02, -0.02], atol=1e-6)
    np.testing.assert_allclose(n[1], [0, 0, 1], atol=1e-7)
    # the riser is a steep ramp: its normal points back, against the walking direction
    hr, nr = _surface([[1.005, 0.0, 0.0]], step_x=1.0, step_h=0.05)
    assert hr[0] < 0 and nr[0, 0] < -0.9 and nr[0, 2] > 0
    hd, _ = _surface([[1.2, 0.0, -0.03]], step_x=1.0, step_h=-0.05)
    np.testing.assert_allclose(hd, [0.02], atol=1e-6)  # 2 cm above the lower tread


def test_contact_force_is_along_the_ramp_normal(contact_params):
    # both feet 1 mm into an uphill ramp of 20 %, resting: the force is normal to it
    row = jnp.asarray(contact.terrain_row(ramp_x=0.5, ramp_slope=0.2), F32)
    pc = np.zeros((2, 2, 3))
    pc[:, 0, 0], pc[:, 1, 0] = 1.0, 1.2
    pc[0, :, 1], pc[1, :, 1] = 0.1, -0.1
    pc[..., 2] = 0.2 * (pc[..., 0] - 0.5) - 0.001 * math.sqrt(1.04)
    pv = np.repeat(pc[:, :, None, :], 2, axis=2)
    pc, pv = jnp.asarray(pc, F32), jnp.asarray(pv, F32)
    surface = contact.terrain_surface(pc, row)
    np.testing.assert_allclose(np.asarray(surface[0]), -0.001, atol=2e-6)
    _, out = contact.forces(contact.init_state(pv), pc, jnp.zeros_like(pc), pv,
                            jnp.zeros_like(pv), contact_params,
                            contact.ground_from_slope(0.0), surface=surface)
    f = np.asarray(out.foot_force)
    n = np.array([-0.2, 0.0, 1.0]) / math.sqrt(1.04)
    for k in range(2):
        np.testing.assert_allclose(f[k] / np.linalg.norm(f[k]), n, atol=1e-5)
    np.testing.assert_allclose(np.asarray(out.normal), 81.5e3 * 0.001, rtol=1e-3)


@pytest.fixture(scope="module")
def steps(fast_compile):
    """One jitted step of the nominal walker: the batch's plane, and the walker's
    own terrain."""
    phys = sim.default_phys()
    pv = jnp.asarray(params.default_table().nominal, F32)
    out = {}
    for on in (False, True):
        env = sim.make_env(sim.with_options(LEAN, terrain=on))
        init = jax.jit(lambda p, row, e=env: sim.init_state(e, p, phys, row))
        fn = jax.jit(lambda s, e=env: sim.step(e, pv, phys, s)[0])
        row = jnp.asarray(contact.terrain_row(), F32)
        s0 = init.lower(pv, row).compile(fast_compile)(pv, row)
        out[on] = (init.lower(pv, row).compile(fast_compile), fn.lower(s0).compile(fast_compile))
    return out, pv


def _leaves(s):
    return [np.asarray(x) for x in jax.tree.leaves(s.replace(terrain=None))]


def test_level_terrain_equals_the_plane(steps):
    (init0, f0), (init1, f1) = steps[0][False], steps[0][True]
    pv = steps[1]
    row = jnp.asarray(contact.terrain_row(), F32)
    a, b = init0(pv, row), init1(pv, row)
    for x, y in zip(_leaves(a), _leaves(b), strict=True):
        np.testing.assert_array_equal(x, y)
    for x, y in zip(_leaves(f0(a)), _leaves(f1(b)), strict=True):
        np.testing.assert_array_equal(x, y)


def test_ramp_and_step_ahead_change_nothing_at_the_start(steps):
    (_, _), (init1, f1) = steps[0][False], steps[0][True]
    pv = steps[1]
    ref = f1(init1(pv, jnp.asarray(contact.terrain_row(), F32)))
    for row in (contact.terrain_row(ramp_x=2.0, ramp_slope=0.1),
                contact.terrain_row(step_x=1.0, step_h=-0.1)):
        got = f1(init1(pv, jnp.asarray(row, F32)))
        for x, y in zip(_leaves(ref), _leaves(got), strict=True):
            np.testing.assert_array_equal(x, y)


def test_start_on_a_plane_row_is_placed_as_on_the_plane(steps):
    init1 = steps[0][True][0]
    pv = steps[1]
    s = init1(pv, jnp.asarray(contact.terrain_row(slope=0.05), F32))
    env = sim.make_env(LEAN)
    ref = jax.jit(lambda p: sim.init_state(env, p, scenario.Scenario(slope=0.05).phys()))(pv)
    np.testing.assert_allclose(np.asarray(s.data.qpos), np.asarray(ref.data.qpos), atol=2e-6)


@pytest.mark.parametrize("terrain, match", [
    ({"ramp_start_m": 3.0}, "both"),
    ({"step_height_m": 0.05}, "both"),
    ({"step_riser_m": 0.02}, "without a step"),
    ({"ramp_start_m": 0.1, "ramp_slope": 0.05}, "ahead"),
    ({"ramp_start_m": 3.0, "ramp_slope": 0.6}, "steeper"),
    ({"slope": 0.3, "ramp_start_m": 3.0, "ramp_slope": 0.3}, "steeper"),
    ({"step_at_m": 3.0, "step_height_m": 0.5}, "higher"),
    ({"step_at_m": 3.0, "step_height_m": 0.05, "step_riser_m": 0.0}, "positive"),
])
def test_bad_terrain_is_refused(terrain, match):
    with pytest.raises(scenario.ScenarioError, match=match):
        scenario.from_mapping({"terrain": terrain})


def test_scenario_terrain_row():
    sc = scenario.from_mapping({"terrain": {"slope": 0.01, "step_at_m": 3.0,
                                            "step_height_m": -0.04}})
    assert sc.has_terrain and not scenario.Scenario(slope=0.05).has_terrain
    row = dict(zip(contact.TERRAIN_FIELDS, sc.terrain_row(), strict=True))
    assert row["slope"] == 0.01 and row["step_x"] == 3.0 and row["step_h"] == -0.04
    assert row["ramp_slope"] == 0.0 and row["ramp_x"] >= contact.FAR


@pytest.mark.slow  # two batch shapes of the C kernel's evaluation: 1-3 minutes here
def test_terrain_grid_point_alone_equals_the_point_in_the_grid():
    """Walkers of one batch do not interact: a terrain run alone gives the summary it
    gives inside a batch of other terrains, and a 4 cm step 0.5 m ahead changes the
    walk once the feet reach it."""
    vec = params.load(params.ASSETS / "params" / "walk_1p3_tightrope.toml")
    scs = [scenario.Scenario(), scenario.Scenario(step_at_m=0.5, step_height_m=0.04),
           scenario.Scenario(slope=0.02)]
    grid = scenario.run_scenarios(vec, sim.SimConfig(), scs, 1.0)
    alone = scenario.run_scenarios(vec, sim.SimConfig(), scs[1:2] + scs[:1], 1.0)
    for k in ("t_walk", "distance_m", "energy_J"):
        np.testing.assert_array_equal(np.asarray(grid[k])[1], np.asarray(alone[k])[0])
        np.testing.assert_array_equal(np.asarray(grid[k])[0], np.asarray(alone[k])[1])
    assert float(grid["energy_J"][1]) != float(grid["energy_J"][0])


# ---------------------------------------------------------------------------
# the cost's v_tgt schedule (cost.v_schedule, a scenario's [task] v_tgt)
# ---------------------------------------------------------------------------
def test_schedule_error_by_segment():
    from reflex_mjx import cost

    sched = ((0.0, 1.0), (10.0, 2.0))
    # 10 m in the first 10 s (1 m/s), then 15 m in 10 s (1.5 m/s): errors 0 and 0.5
    err = cost.schedule_error(jnp.asarray([0.0, 10.0]), jnp.asarray(25.0),
                              jnp.asarray(20.0), sched)
    assert float(err) == pytest.approx(0.25)
    with pytest.raises(ValueError, match="increase"):
        cost.check_schedule([(0.0, 1.0), (0.0, 1.2)])


def test_schedule_marks_and_cost(fast_compile):
    """Over 0.4 s of the nominal walker, a schedule records the COM when each target
    begins, and the steady branch's speed error is the schedule's."""
    from reflex_mjx import cost

    sched = ((0.0, 1.3), (0.2, 1.0))
    cfg = sim.with_options(LEAN, **{"cost.v_schedule": sched})
    env = sim.make_env(cfg)
    phys = sim.default_phys()
    pv = jnp.asarray(params.default_table().nominal, F32)
    n = sim.n_steps_for(0.4, cfg.dt)

    def run(p):
        s = sim.init_state(env, p, phys)
        s1, rec = sim.advance(env, p, phys, s, n, 1)
        return s, s1, rec

    s0, s1, rec = jax.jit(run).lower(pv).compile(fast_compile)(pv)
    com_x = np.asarray(rec.com[:, 0])
    k = int(round(0.2 / cfg.dt))  # the step whose start time is 0.2 s
    assert float(s1.marks[0]) == pytest.approx(float(s0.com0[0]), abs=1e-6)
    assert abs(float(s1.marks[1]) - com_x[k - 1]) < 2e-3  # the COM at 0.2 s
    out = jax.device_get(jax.jit(lambda s: sim.summarize(env, s, 0.4))(s1))
    want = cost.schedule_error(s1.marks, out["final_com"][0], out["t_walk"], sched)
    np.testing.assert_allclose(out["schedule_speed_error_mps"], want, rtol=1e-6)


def test_scenario_task_table():
    sc = scenario.from_mapping({"task": {"v_tgt": [[0.0, 1.3], [10.0, 1.6]]}}, 20.0)
    assert sc.v_schedule == ((0.0, 1.3), (10.0, 1.6))
    cfg = sc.sim_config(sim.SimConfig())
    assert cfg.cost.v_schedule == sc.v_schedule
    for raw, match in (({"v_tgt": [[0.0, 1.3], [30.0, 1.0]]}, "after the end"),
                       ({"v_tgt": [[5.0, 1.3], [1.0, 1.0]]}, "increase"),
                       ({"v_tgt": 1.3}, "pairs"), ({"speed": 1}, "unknown task")):
        with pytest.raises(scenario.ScenarioError, match=match):
            scenario.from_mapping({"task": raw}, 20.0)


def test_shipped_scenarios_load():
    files = sorted((params.ASSETS / "scenarios").glob("*.toml"))
    assert len(files) >= 4
    kinds = set()
    for f in files:
        sc = scenario.load(f, duration=30.0)
        kinds |= {"terrain"} if sc.has_terrain else set()
        kinds |= {"push"} if sc.push is not None else set()
        kinds |= {"task"} if sc.v_schedule else set()
    assert kinds == {"terrain", "push", "task"}


@pytest.mark.slow  # a 4 s walk onto a step, and the level walk
def test_cli_simulate_onto_a_step(tmp_path):
    """`reflex-mjx simulate --scenario` with a step 1 m ahead: the walk is the level
    walk until the feet reach it and differs after; the summary names the terrain."""
    import json

    from reflex_mjx import cli

    sc = tmp_path / "step.toml"
    sc.write_text("[terrain]\nstep_at_m = 1.0\nstep_height_m = -0.02\n")
    walk = str(params.ASSETS / "params" / "walk_1p3.toml")
    for name, extra in (("a", ["--scenario", str(sc)]), ("b", [])):
        assert cli.main(["simulate", "--params", walk, "--duration", "3",
                         "--out", str(tmp_path / name), *extra]) == 0
    a = json.loads((tmp_path / "a" / "summary.json").read_text())
    b = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert a["terrain"]["step_x"] == 1.0 and a["terrain"]["step_h"] == -0.02
    assert a["distance_m"] != b["distance_m"]
