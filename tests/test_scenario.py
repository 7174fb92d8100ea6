"""Scenarios: each feature changes what it should and nothing else; bad input is one
clear error."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from reflex_mjx import cli, params, scenario, sim

LEAN = sim.SimConfig(pipeline="lean")  # the step's push code is the same on every pipeline


@pytest.fixture(scope="module")
def one_step(fast_compile):
    """One jitted step of the nominal walker, with and without the push code."""
    phys = sim.default_phys()
    pv = jnp.asarray(params.default_table().nominal, jnp.float32)
    steps = {}
    env0 = sim.make_env(LEAN)  # the initial state does not depend on the push option
    init = jax.jit(lambda p: sim.init_state(env0, p, phys))
    s0 = init.lower(pv).compile(fast_compile)(pv)
    for on in (False, True):
        env = sim.make_env(sim.with_options(LEAN, pushes=on))
        fn = jax.jit(lambda s, e=env: sim.step(e, pv, phys, s)[0])
        steps[on] = (fn.lower(s0).compile(fast_compile), s0)
    return steps, phys


def test_zero_push_equals_no_push(one_step):
    steps, _ = one_step
    f_off, s0 = steps[False]
    f_on, _ = steps[True]
    row = scenario.push_row("forward", 0.0, 0.0, 1.0)
    a = f_off(s0)
    b = f_on(s0.replace(push=jnp.asarray(row)))
    for x, y in zip(jax.tree.leaves(a.replace(push=None)), jax.tree.leaves(b.replace(push=None)),
                    strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_push_accelerates_the_body_in_its_direction_only_while_on(one_step):
    steps, _ = one_step
    f_on, s0 = steps[True]
    ref = f_on(s0)  # zero push row
    mass = float(sim.make_env(LEAN).spec.total_mass)
    dt = LEAN.dt
    for name, axis, sign in (("forward", 0, 1), ("left", 1, 1), ("right", 1, -1)):
        row = scenario.push_row(name, 800.0, 0.0, 0.1)
        got = f_on(s0.replace(push=jnp.asarray(row)))
        dv = np.asarray(got.data.qvel[:3] - ref.data.qvel[:3])
        # the COM gains F dt / m; the free joint's linear velocity is of the trunk
        # frame, close to it for one step
        # between F dt / m_total (all the body rigidly) and twice that (the trunk
        # alone carries some 2/3 of the mass)
        assert 0.8 < sign * dv[axis] / (800.0 * dt / mass) < 2.0, (name, dv)
        assert abs(dv[1 - axis]) < 0.2 * abs(dv[axis])
    late = scenario.push_row("forward", 800.0, 0.5, 0.1)  # starts later: nothing yet
    got = f_on(s0.replace(push=jnp.asarray(late)))
    np.testing.assert_array_equal(np.asarray(got.data.qvel), np.asarray(ref.data.qvel))


def test_level_scenario_is_the_default_ground():
    a, b = scenario.Scenario().phys(), sim.default_phys()
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    up = scenario.from_mapping({"terrain": {"slope": 0.05}}).phys()
    assert float(up.ground.normal[0]) < 0 < float(up.ground.normal[2])  # tilted toward -x


@pytest.mark.slow  # two batch shapes of the C kernel's evaluation: 1-3 minutes here
def test_grid_point_alone_equals_the_point_in_the_grid():
    """Walkers of one batch do not interact: a push row run alone gives the summary it
    gives inside a batch of other pushes (the default evaluation: the C step kernel
    where a compiler is found)."""
    vec = params.load(params.ASSETS / "params" / "walk_1p3_tightrope.toml")
    phys = sim.default_phys()
    rows = np.stack([scenario.push_row(d, m, 0.1, 0.1)
                     for d, m in (("forward", 300.0), ("left", 150.0), ("backward", 0.0))])
    grid = scenario.run_pushes(vec, sim.SimConfig(), phys, rows, 0.3)
    alone = scenario.run_pushes(vec, sim.SimConfig(), phys, rows[1:2], 0.3)
    for k in ("t_walk", "distance_m", "energy_J", "push_max_lateral_m"):
        np.testing.assert_array_equal(np.asarray(grid[k])[1], np.asarray(alone[k])[0])
    assert float(grid["push_max_lateral_m"][1]) > float(grid["push_max_lateral_m"][2])


@pytest.mark.parametrize("raw, match", [
    ({"wind": {}}, "unknown scenario table"),
    ({"terrain": {"slope": 0.9}}, "steeper"),
    ({"terrain": {"bumps": 1}}, "unknown terrain field"),
    ({"push": {"magnitude_n": 10, "duration_s": -0.1, "start_s": 1}}, "positive"),
    ({"push": {"magnitude_n": 10, "duration_s": 0.1}}, "start_s"),
    ({"push": {"magnitude_n": 10, "impulse_bws": 1, "duration_s": 0.1, "start_s": 1}},
     "one of"),
    ({"push": {"magnitude_n": 10, "duration_s": 0.1, "start_s": 30}}, "after the end"),
    ({"push": {"magnitude_n": 10, "duration_s": 0.1, "start_s": 1, "direction": "up"}},
     "direction"),
    ({"push": {"magnitude_n": 10, "duration_s": 0.1, "start_phase_pct": 120}}, "100"),
    ({"push": [{"magnitude_n": 10}]}, "one \\[push\\]"),
])
def test_bad_scenarios_are_refused(raw, match):
    with pytest.raises(scenario.ScenarioError, match=match):
        scenario.from_mapping(raw, duration=20.0)


def test_impulse_and_phase_forms():
    sc = scenario.from_mapping({"push": {"impulse_bws": 0.1, "duration_s": 0.2,
                                         "start_phase_pct": 30, "leg": "right"}})
    assert sc.push.magnitude_n == pytest.approx(0.1 * scenario.body_weight() / 0.2)
    assert sc.push.start_s is None and sc.push.leg == "right"
    starts = scenario.phase_starts([1.0, 6.0, 7.0, 8.2], 50.0, 5.0, 2)
    assert starts == pytest.approx([6.5, 7.6])
    with pytest.raises(scenario.ScenarioError, match="heel strikes"):
        scenario.phase_starts([1.0, 6.0], 50.0, 5.0, 2)


def test_cli_scenario_errors_exit_2(tmp_path, capsys):
    bad = tmp_path / "s.toml"
    bad.write_text("[push]\nmagnitude_n = 10\nduration_s = 0.1\nstart_s = 9\n")
    assert cli.main(["simulate", "--duration", "1", "--scenario", str(bad),
                     "--out", str(tmp_path / "o")]) == 2
    assert "after the end" in capsys.readouterr().err
    assert cli.main(["perturb", "--phases", "120", "--out", str(tmp_path / "p")]) == 2
    assert cli.main(["simulate", "--duration", "1", "--scenario", str(tmp_path / "none.toml"),
                     "--out", str(tmp_path / "o")]) == 2


@pytest.mark.slow  # a 4 s walk with the push compiled in, and its unperturbed twin
def test_cli_simulate_with_a_scenario(tmp_path):
    """`reflex-mjx simulate --scenario` places a phase-given push on the unperturbed
    walk's heel strikes and reports it; a 0 N push walks like no scenario."""
    import json

    sc = tmp_path / "push.toml"
    sc.write_text('[push]\ndirection = "left"\nmagnitude_n = 0.0\nduration_s = 0.1\n'
                  'start_phase_pct = 30\nleg = "left"\nafter_s = 1.5\n')
    walk = str(params.ASSETS / "params" / "walk_1p3_tightrope.toml")
    assert cli.main(["simulate", "--params", walk, "--duration", "4", "--scenario", str(sc),
                     "--out", str(tmp_path / "a")]) == 0
    assert cli.main(["simulate", "--params", walk, "--duration", "4",
                     "--out", str(tmp_path / "b")]) == 0
    a = json.loads((tmp_path / "a" / "summary.json").read_text())
    b = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert a["push"]["f_left_n"] == 0.0 and 1.5 < a["push"]["t_start_s"] < 3.0
    assert a["fell"] == b["fell"] and a["distance_m"] == b["distance_m"]


@pytest.mark.slow  # three pipelines' steps: about a minute
def test_push_wrench_agrees_across_pipelines():
    """The push's generalized force: lean (trunk Jacobian) and fused (scalar tree)
    against the reference, MJX's xfrc_applied accumulation (measured: 0 and 6e-8 m/s
    in one step of an 800 N pulse)."""
    phys = sim.default_phys()
    pv = jnp.asarray(params.default_table().nominal, jnp.float32)
    row = jnp.asarray(scenario.push_row("left", 800.0, 0.0, 0.1))
    dv = {}
    for pipe in ("mjx", "lean", "fused"):
        env = sim.make_env(sim.SimConfig(pipeline=pipe, pushes=True))
        s0 = jax.jit(lambda p, e=env: sim.init_state(e, p, phys))(pv)
        step = jax.jit(lambda s, e=env: sim.step(e, pv, phys, s)[0])
        dv[pipe] = np.asarray(step(s0.replace(push=row)).data.qvel - step(s0).data.qvel)
    assert np.max(np.abs(dv["mjx"])) > 1e-3
    for pipe in ("lean", "fused"):
        np.testing.assert_allclose(dv[pipe], dv["mjx"], atol=1e-6)


def test_push_set_cost_options_are_checked():
    from reflex_mjx import optimize

    ok = optimize.OptimizeConfig(duration=4.0, pushes=(("left", 80.0, 2.0, 0.1),))
    ok.validate()
    for kw, match in [({"pushes": (("up", 80.0, 2.0, 0.1),)}, "direction"),
                      ({"pushes": (("left", 80.0, 5.0, 0.1),)}, "start inside"),
                      ({"pushes": (("left", -1.0, 2.0, 0.1),)}, "magnitude"),
                      ({"pushes": (("left", 80.0),)}, "direction, magnitude"),
                      ({"pushes": (("left", 80.0, 2.0, 0.1),), "robust": 2}, "combine"),
                      ({"push_score": "median"}, "push_score")]:
        with pytest.raises(ValueError, match=match):
            optimize.OptimizeConfig(duration=4.0, **kw).validate()


@pytest.mark.slow  # the push-set evaluation next to the plain one: about a minute here
def test_push_set_evaluation_scores_over_the_pushes():
    """An optimizer's push set: zero-force pushes score exactly as the plain
    evaluation; a hard shove makes the worst replica the pushed one, and the mean
    score lies between the unpushed and the worst cost."""
    import jax.numpy as jnp

    from reflex_mjx import population

    vec = params.load(params.ASSETS / "params" / "walk_1p3_tightrope.toml")
    phys = sim.default_phys()
    env = sim.make_env(sim.with_options(sim.SimConfig(), pushes=True))
    n = sim.n_steps_for(0.6, env.cfg.dt)
    pop = jnp.asarray(np.stack([vec, vec]), jnp.float32)
    plain = jax.jit(population.make_population_eval(sim.make_env(sim.SimConfig()), phys, n))
    zero = np.zeros((2, len(sim.PUSH_FIELDS)), np.float32)
    same = jax.jit(population.make_push_population_eval(env, phys, n, zero))
    np.testing.assert_array_equal(np.asarray(same(pop)["cost"]), np.asarray(plain(pop)["cost"]))
    rows = np.stack([zero[0], scenario.push_row("forward", 2000.0, 0.1, 0.2)])
    worst = jax.device_get(jax.jit(population.make_push_population_eval(env, phys, n, rows))(pop))
    mean = jax.device_get(jax.jit(population.make_push_population_eval(env, phys, n, rows,
                                                                       "mean"))(pop))
    c0 = float(np.asarray(plain(pop)["cost"])[0])
    assert bool(worst["fell"][0]) and float(worst["cost"][0]) > c0
    assert float(mean["cost"][0]) == pytest.approx(0.5 * (c0 + float(worst["cost"][0])), rel=1e-5)
