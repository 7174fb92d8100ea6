"""Simulator-level tests: MJX vs MuJoCo C, rollout invariants, batching, recompiles."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from reflex_mjx import model, params, sim


@pytest.fixture(scope="module")
def env():
    return sim.make_env()


@pytest.fixture(scope="module")
def phys():
    return sim.default_phys()


@pytest.fixture(scope="module")
def nominal():
    return jnp.asarray(params.default_table().nominal, jnp.float32)


@pytest.fixture(scope="module")
def init(env):
    """sim.init_state compiled once (op by op it takes tens of seconds)."""
    return jax.jit(lambda p, ph: sim.init_state(env, p, ph))


@pytest.mark.parametrize("pipeline", [
    "lean",
    # the default pipeline: a 40-50 s compile; it equals the MJX stages quantity by
    # quantity in the default run (tests/test_rigid.py)
    pytest.param("fused", marks=pytest.mark.slow)])
def test_split_step_matches_mujoco_c(pipeline, phys, nominal, fast_compile):
    """Our split step and mujoco.mj_step agree when fed the same applied forces.

    The walker is lifted 0.3 m so no contact (and no implicit contact damping)
    acts; the muscle and joint-limit torques and the foot forces are applied
    identically to both engines for 40 steps.
    """
    env = sim.make_env(sim.SimConfig(pipeline=pipeline))
    init = jax.jit(lambda p, ph: sim.init_state(env, p, ph))
    s0 = init.lower(nominal, phys).compile(fast_compile)(nominal, phys)
    d = s0.data
    s0 = s0.replace(data=d.replace(qpos=d.qpos.at[2].add(0.3),
                                   qvel=d.qvel.at[6:].set(0.3)))
    step = jax.jit(lambda s: sim.step(env, nominal, phys, s)[0])
    step = step.lower(s0).compile(fast_compile)  # 40 steps
    m_c = model.load_mj_model(dt=env.cfg.dt)
    d_c = mujoco.MjData(m_c)
    d_c.qpos[:] = np.asarray(s0.data.qpos)
    d_c.qvel[:] = np.asarray(s0.data.qvel)
    s = s0
    max_dq = max_dv = 0.0
    for _ in range(40):
        s_new = step(s)
        # the forces the MJX step applied in this step
        d_c.qfrc_applied[:] = np.asarray(s_new.data.qfrc_applied)
        d_c.xfrc_applied[:] = np.asarray(s_new.data.xfrc_applied)
        mujoco.mj_step(m_c, d_c)
        max_dq = max(max_dq, np.max(np.abs(d_c.qpos - np.asarray(s_new.data.qpos))))
        max_dv = max(max_dv, np.max(np.abs(d_c.qvel - np.asarray(s_new.data.qvel))))
        # continue both from the C state so errors do not compound through feedback
        s = s_new.replace(data=s_new.data.replace(qpos=jnp.asarray(d_c.qpos, jnp.float32),
                                                  qvel=jnp.asarray(d_c.qvel, jnp.float32)))
    assert max_dq < 1e-4, max_dq
    assert max_dv < 1e-3, max_dv
    assert float(np.abs(d_c.time - float(s.data.time))) < 1e-6


def test_rollout_summary_is_finite_and_a_fall_is_a_fall(phys, nominal):
    # the summary does not depend on the rigid-body pipeline: the lean one compiles
    # in half the time of the default (fused), which the split-step test above and
    # the step kernels' tests exercise
    env = sim.make_env(sim.SimConfig(pipeline="lean"))
    n = 3000  # 1.5 s: the nominal walker falls before that
    out = jax.jit(lambda v: sim.evaluate(env, v, phys, n))(nominal)
    out = jax.device_get(out)
    for k in ("cost", "t_walk", "energy_J", "cot"):
        assert np.all(np.isfinite(out[k])), k
    assert bool(out["fell"])
    assert 0.2 < float(out["t_walk"]) < 1.5
    # eq. 6 fall branch: 2 c_L - t_walk
    assert float(out["cost"]) == pytest.approx(200.0 - float(out["t_walk"]), abs=1e-4)
    assert float(out["energy_J"]) > 0


@pytest.mark.slow  # 27 s; the default run checks the optimizer's default path, the C kernel's
# freeze (tests/test_ckernel.py::test_c_kernel_freezes_a_diverged_walker)
def test_diverged_walker_gets_finite_worst_cost(phys, nominal, fast_compile):
    """A state that blows up is frozen at its last finite state and costs a fall
    (the XLA step, on the lean pipeline, which compiles in half the time; the C
    kernel's freeze is tests/test_ckernel.py::test_c_kernel_freezes_a_diverged_walker)."""
    env = sim.make_env(sim.SimConfig(pipeline="lean"))
    s0 = jax.jit(lambda p, ph: sim.init_state(env, p, ph))(nominal, phys)
    d = s0.data
    s_bad = s0.replace(data=d.replace(qvel=d.qvel.at[6].set(jnp.inf)))

    def run(s):
        s, _ = jax.lax.scan(lambda c, _: (sim.step(env, nominal, phys, c)[0], None), s, None,
                            length=20)
        return sim.summarize(env, s, 20 * env.cfg.dt)

    out = jax.device_get(jax.jit(run).lower(s_bad).compile(fast_compile)(s_bad))
    assert bool(out["fell"])
    assert np.isfinite(out["cost"]) and 199.0 <= float(out["cost"]) <= 200.0


@pytest.mark.slow  # 34-60 s; test_optimize checks that generations never recompile
def test_vmap_equals_single_and_no_recompile(env, phys, nominal, fast_compile):
    n = 400
    tab = params.default_table()
    rng = np.random.default_rng(0)
    z = np.clip(params.to_unit(tab.nominal, tab) + 0.02 * rng.standard_normal((3, 48)), 0, 1)
    pop = jnp.asarray(params.from_unit(z, tab), jnp.float32)
    batched = jax.jit(jax.vmap(lambda v: sim.evaluate(env, v, phys, n)["final_com"]),
                      compiler_options=fast_compile)
    single = jax.jit(lambda v: sim.evaluate(env, v, phys, n)["final_com"],
                     compiler_options=fast_compile)
    b = np.asarray(batched(pop))
    for i in range(3):
        np.testing.assert_allclose(b[i], np.asarray(single(pop[i])), atol=2e-4)
    # new parameter values never trigger a recompile
    batched(pop + 0.0)
    batched(pop[::-1])
    assert batched._cache_size() == 1
    assert single._cache_size() == 1


@pytest.mark.slow  # 30 s; the default run records through `reflex-mjx simulate` (test_cli)
def test_record_shapes(env, phys, nominal, fast_compile):
    fn = jax.jit(lambda v: sim.rollout(env, v, phys, 105, record_every=10))
    s, rec = fn.lower(nominal).compile(fast_compile)(nominal)
    assert rec.qpos.shape == (10, 15)
    assert rec.grf.shape == (10, 2, 4)
    assert rec.stim.shape == (10, 2, 9)
    assert int(s.i) == 105
    np.testing.assert_allclose(np.asarray(rec.t)[:2], [10 * env.cfg.dt, 20 * env.cfg.dt],
                               rtol=1e-5)
    stim = np.asarray(rec.stim)
    assert stim.min() >= 0.01 - 1e-6 and stim.max() <= 1.0 + 1e-6


def test_initial_state_places_stance_foot_on_ground(env, phys, nominal, init):
    s = init(nominal, phys)
    sp = env.spec
    z = np.asarray(s.data.site_xpos)[np.array(sp.center_sites)][:, :, 2]
    stance = 1  # right leg starts in stance
    assert abs(z[stance].min()) < 1e-5
    assert z.min() > -1e-5  # no contact point below ground
    act = np.asarray(s.muscle.act)
    assert np.allclose(act, 0.01)


def test_slope_contact_ground_normal(env, nominal, init):
    """On a 10 % incline the initial stance foot touches the inclined plane."""
    ph = sim.default_phys(slope=0.1)
    s = init(nominal, ph)
    from reflex_mjx import contact

    pc = np.asarray(s.data.site_xpos)[np.array(env.spec.center_sites)]
    h = np.asarray(contact.height(jnp.asarray(pc), ph.ground))
    assert abs(h[1].min()) < 1e-5


def test_bad_pipeline_options_are_refused():
    with pytest.raises(ValueError, match="pipeline"):
        sim.make_env(sim.with_options(sim.SimConfig(), pipeline="fast"))
    with pytest.raises(ValueError, match="fused_stages"):
        sim.make_env(sim.with_options(sim.SimConfig(), fused_stages="yes"))


@pytest.mark.slow  # a 25-50 s compile; the default run checks the C kernel's walk against it
def test_lean_pipeline_matches_mjx_reference(walk_2s):
    """The lean path (lean MJX stages, foot Jacobians) and the reference path
    (full mjx.fwd_position/fwd_velocity + xfrc_accumulate) agree on a 2 s walk.

    Tolerance: both compute the same quantities in float32 with reordered sums,
    so they may differ by rounding, which a walker amplifies; 1e-3 relative on
    distance, energy and CoT over 2 s is far below the 0.5 ms time-step error
    (2.5 % in distance, benchmarks/RESULTS.md)."""
    out = {"lean": walk_2s["lean", 1], "mjx": walk_2s["mjx", 1]}
    assert not bool(out["lean"]["fell"]) and not bool(out["mjx"]["fell"])
    for k in ("distance_m", "energy_J", "cot"):
        np.testing.assert_allclose(np.asarray(out["lean"][k]), np.asarray(out["mjx"][k]),
                                   rtol=1e-3, atol=1e-4)
    assert int(out["lean"]["n_strikes"]) == int(out["mjx"]["n_strikes"])


@pytest.mark.slow
def test_scan_unrolling_changes_nothing(walk_2s):
    """The 2 s walk with the rollout's scan unrolled by 2 equals the plain one."""
    phys = sim.default_phys()
    pv = jnp.asarray(params.load(params.ASSETS / "params" / "walk_1p3_tightrope.toml"), jnp.float32)
    e = sim.make_env(sim.with_options(sim.SimConfig(), pipeline="lean"))
    got = jax.jit(lambda p: sim.evaluate(e, p, phys, sim.n_steps_for(2.0, 5e-4), unroll=2))(pv)
    for k in ("distance_m", "energy_J", "cot"):
        np.testing.assert_allclose(np.asarray(got[k]), np.asarray(walk_2s["lean", 1][k]),
                                   rtol=1e-5, atol=1e-6)


@pytest.mark.slow
def test_fused_pipeline_matches_mjx_reference(walk_2s):
    """The fused rigid-body pipeline (reflex_mjx.rigid, the package default) and the
    reference path agree on a 2 s walk of the shipped gait.

    Tolerance: the two compute the same dynamics with differently ordered float32
    arithmetic, and the contact/stance switches of a walker amplify rounding. On
    this gait the reference path itself moves by 5e-5 (distance) to 9e-4 (energy,
    CoT) relative between float32 and float64 (benchmarks/RESULTS.md), and the
    fused path stays within that spread of it; 5e-3 relative leaves room for other
    CPUs' rounding and is still 5x below the 0.5 ms time-step error (2.5 %).
    Slow: the XLA compile of the fused step; the default run checks the fused
    step per step (tests/test_rigid.py, the step kernels' scalar program) and
    the C kernel, which runs it, against this reference walk."""
    out = {"fused": walk_2s["fused", 1], "mjx": walk_2s["mjx", 1]}
    assert not bool(out["fused"]["fell"]) and not bool(out["mjx"]["fell"])
    for k in ("distance_m", "energy_J", "cot", "final_com"):
        np.testing.assert_allclose(np.asarray(out["fused"][k]), np.asarray(out["mjx"][k]),
                                   rtol=5e-3, atol=2e-2 if k != "energy_J" else 0.0,
                                   err_msg=k)
    assert int(out["fused"]["n_strikes"]) == int(out["mjx"]["n_strikes"])


@pytest.mark.slow  # 1-3 min of compiling; tests/test_contact.py checks the force law
@pytest.mark.parametrize("pipeline", ["lean", "fused"])
def test_shank_contact_wrench_matches_mujoco_c(phys, nominal, pipeline, fast_compile):
    """With contact.legs="shanks" and the shanks overlapping (both hips adducted,
    walker lifted off the ground) the shanks push each other apart; the step maps
    that wrench to joint space as MuJoCo C does with the same xfrc_applied."""
    cfg = sim.with_options(sim.SimConfig(), pipeline=pipeline,
                           **{"contact.legs": "shanks"})
    e = sim.make_env(cfg)
    s0 = jax.jit(lambda p, ph: sim.init_state(e, p, ph))(nominal, phys)
    d = s0.data
    q = d.qpos.at[2].add(0.3)
    q = q.at[7].set(-0.1).at[11].set(-0.1)  # hips adducted: the ankles 1.6 cm apart
    q = q.at[8].set(0.1).at[12].set(0.1).at[9].set(0.1).at[13].set(0.1)  # legs side by side
    s0 = s0.replace(data=d.replace(qpos=q))
    step = jax.jit(lambda s: sim.step(e, nominal, phys, s)[0])
    step = step.lower(s0).compile(fast_compile if pipeline == "lean" else None)
    m_c = model.load_mj_model(dt=e.cfg.dt)
    d_c = mujoco.MjData(m_c)
    d_c.qpos[:] = np.asarray(s0.data.qpos)
    d_c.qvel[:] = np.asarray(s0.data.qvel)
    s_new = step(s0)
    shanks = np.array(e.spec.shank_bodies)
    f = np.asarray(s_new.data.xfrc_applied)[shanks, :3]
    assert np.linalg.norm(f[0]) > 50.0  # the shanks overlap: a real contact force
    np.testing.assert_allclose(f[0], -f[1], atol=1e-3)
    assert f[0, 1] > 0.0  # the left shank is pushed to the left
    d_c.qfrc_applied[:] = np.asarray(s_new.data.qfrc_applied)
    d_c.xfrc_applied[:] = np.asarray(s_new.data.xfrc_applied)
    mujoco.mj_step(m_c, d_c)
    np.testing.assert_allclose(np.asarray(s_new.data.qvel), d_c.qvel, atol=2e-3)


@pytest.mark.parametrize("term, bound, joint, counted", [
    ("ankle", -0.5, "ANKLE", "swing"),  # below any ankle angle: every swing sample counts
    ("knee", 0.05, "KNEE", "stance"),
])
def test_angle_shaping_integrates_the_angle_above_its_bound(phys, nominal, fast_compile,
                                                            term, bound, joint, counted):
    """The ankle / knee search-shaping integral equals the same sum over the recorded
    walk: dt x max(0, angle - bound) over the legs whose foot is unloaded (ankle
    dorsiflexion) or loaded (knee flexion), from the recorded angles."""
    from reflex_mjx import constants, cost

    bound_key = {"ankle": "ankle_swing_max", "knee": "knee_stance_max"}[term]
    env = sim.make_env(sim.with_options(sim.SimConfig(pipeline="lean"),
                                        **{f"cost.w_{term}": 1.0, f"cost.{bound_key}": bound}))
    def run(v):  # rollout() in its two parts, returning the start state too (in the jit:
        # op by op, init_state takes tens of seconds)
        s0 = sim.init_state(env, v, phys)
        return s0.data.qpos, sim.advance(env, v, phys, s0, 400, record_every=1)

    q0, (s, rec) = jax.jit(run).lower(nominal).compile(fast_compile)(nominal)
    q = np.asarray(rec.qpos)[:, constants.QPOS_HINGE0:].reshape(-1, 2, 4)
    # the record holds each step's state after the step and the forces of its start
    angle = np.concatenate([np.asarray(q0)[None, constants.QPOS_HINGE0:].reshape(1, 2, 4),
                            q[:-1]])[:, :, getattr(constants, joint)]
    load = np.linalg.norm(np.asarray(rec.grf)[:, :, :3], axis=-1)
    legs = load <= env.cfg.steady.contact_threshold
    if counted == "stance":
        legs = ~legs
    assert legs.any() and (~legs).any() and (angle[legs] > bound).any()
    want = env.cfg.dt * np.sum(legs * np.maximum(angle - bound, 0.0))
    i = cost.SHAPING_TERMS.index(term)
    np.testing.assert_allclose(float(s.shaping[i]), want, rtol=1e-4)
    assert float(s.shaping[i]) > 0


def test_vgrf_shaping_integrates_the_error_to_the_human_curve(phys, nominal, fast_compile):
    """The vgrf search-shaping integral equals the same sum over the recorded walk:
    dt x (F_z / m g - human(time since touchdown / stance time))^2 over loaded feet,
    with the time since touchdown counted from the recorded foot loads."""
    from reflex_mjx import constants, cost

    env = sim.make_env(sim.with_options(sim.SimConfig(pipeline="lean"),
                                        **{"cost.w_vgrf": 1.0, "cost.vgrf_stance_s": 0.1}))
    fn = jax.jit(lambda v: sim.rollout(env, v, phys, 400, record_every=1))
    s, rec = fn.lower(nominal).compile(fast_compile)(nominal)
    grf = np.asarray(rec.grf, np.float64)
    loaded = np.linalg.norm(grf[:, :, :3], axis=-1) > env.cfg.steady.contact_threshold
    dt = env.cfg.dt
    ground = np.zeros_like(grf[:, :, 0])  # time since touchdown at each step's start
    for k in range(1, len(ground)):
        ground[k] = np.where(loaded[k - 1], ground[k - 1] + dt, 0.0)
    assert loaded.any() and (~loaded).any() and (ground > 0.1).any()
    bw = env.spec.total_mass * constants.GRAVITY
    err = grf[:, :, 2] / bw - np.asarray(cost.human_vgrf(jnp.asarray(ground / 0.1)))
    want = dt * np.sum(loaded * err**2)
    i = cost.SHAPING_TERMS.index("vgrf")
    np.testing.assert_allclose(float(s.shaping[i]), want, rtol=1e-3)
    assert float(s.shaping[i]) > 0


def test_com_swing_placement_off_by_zero_gains(phys, nominal, fast_compile):
    """reflex.swing_placement="com" with zero gains walks exactly as GH2010; with a gain
    the walk changes, and the stance leg's latch holds the COM's forward speed."""
    from reflex_mjx import dynamics

    def walk(**opts):
        env = sim.make_env(sim.with_options(sim.SimConfig(pipeline="lean"), **opts))
        fn = jax.jit(lambda v: sim.rollout(env, v, phys, 400, record_every=400))
        s, _ = fn.lower(nominal).compile(fast_compile)(nominal)
        return env, s

    _, base = walk()
    _, zero = walk(**{"reflex.swing_placement": "com"})
    np.testing.assert_array_equal(np.asarray(zero.data.qpos), np.asarray(base.data.qpos))
    env, fast = walk(**{"reflex.swing_placement": "com", "reflex.swing_v_gain": 0.5,
                        "reflex.swing_v_ref": 0.5})
    assert not np.allclose(np.asarray(fast.data.qpos), np.asarray(base.data.qpos))
    _, vcom = dynamics.com_pos_vel(fast.data, env.spec)
    stance = np.asarray(fast.reflex.stance_prev) > 0.5
    assert stance.any()
    # latched 5 ms (the short delay) ago; the COM's speed changes little in 5 ms
    np.testing.assert_allclose(np.asarray(fast.reflex.com_to)[stance, 0], float(vcom[0]),
                               atol=0.05)
