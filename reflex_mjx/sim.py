"""The neuromechanical walker: MJX rigid bodies + JAX muscles, contact, reflexes.

One step (the "split step" of MJX, no one-step lag for the custom forces):

  fwd_position -> fwd_velocity -> [contact, sensors, delays, reflexes,
  muscles, joint limits] -> fwd_actuation -> fwd_acceleration -> euler

The soft joint-stop damping (spec D.4) is integrated implicitly by handing its
velocity coefficient to MuJoCo's Euler integrator as per-step ``dof_damping``
(the full stop torque is applied explicitly; the integrator's (M + dt D)
solve adds the implicit correction), which keeps the very stiff stop damping
(w_max = 1 deg/s) stable at dt = 0.5 ms.

Everything is for one walker; batching is ``jax.vmap`` in the callers. The
library never jits.

References:
  [SG2013] Song & Geyer 2013. [GH2010] Geyer & Herr 2010.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from reflex_mjx import (constants, contact, cost, delay, dynamics, energy, joints, model, muscle,
                        reflex, rigid, steady, vec)
from reflex_mjx import params as params_lib
from reflex_mjx.model import mjx
from reflex_mjx.types import Array, static_field, struct


@struct
class SimConfig:
    """Static simulation settings; every spec choice is a named option.

    Attributes:
      dt: time step [s] (default 0.5 ms).
      stance_leg: leg that starts in stance, "r" or "l" [INFERRED F.3].
      muscle_substeps: explicit-Euler substeps of the muscle ODE per step.
      muscle, reflex, contact, fall, energy, steady, cost: option structs.
      initial_height: "stance" (stance foot just touches, F.3) or "lowest" (the
        lowest contact point of either foot touches).
      pipeline: "fused" (default)
        computes the rigid-body quantities with :mod:`reflex_mjx.rigid`
        (scalar arithmetic unrolled over the tree, which XLA fuses into few
        kernels) and solves the tree-sparse system without MJX's dense
        factorisation; "lean" runs only the MJX stages this model needs
        (kinematics, COM, composite inertia, COM velocities, bias forces) and
        maps the foot forces to joint space with the feet's own Jacobians;
        "mjx" runs the full ``mjx.fwd_position``/``fwd_velocity`` and
        ``xfrc_accumulate`` (the reference path; the two agree to float
        rounding; the fused path agrees within the float32/float64 spread
        of the reference, tests/test_sim.py).
      pushes: apply the force pulse that each walker's ``SimState.push`` holds
        (:mod:`reflex_mjx.scenario`; False, the default, leaves it out of the
        step, so the paper model's step does no extra work).
      terrain: walk on the terrain that each walker's ``SimState.terrain`` row
        holds (:data:`reflex_mjx.contact.TERRAIN_FIELDS`: a plane, a ramp, a
        step) instead of the batch's plane ``PhysParams.ground`` (False, the
        default, keeps the plane and its cheaper step).
      fused_stages: True makes the fused pipeline materialise each stage (tree
        level, elimination group) behind an optimisation barrier, so that XLA
        does not re-compute shared scalar chains inside every consumer; False
        leaves the whole step to XLA's fusion; "auto" (default) is True on
        CPU and False on accelerators, the faster of the two on each
        (benchmarks/RESULTS.md).
    """

    dt: float = static_field(default=0.0005)
    stance_leg: str = static_field(default="r")
    muscle_substeps: int = static_field(default=1)
    muscle: muscle.MuscleOptions = static_field(default=muscle.MuscleOptions())
    reflex: reflex.ReflexOptions = static_field(default=reflex.ReflexOptions())
    contact: contact.ContactOptions = static_field(default=contact.ContactOptions())
    fall: joints.FallOptions = static_field(default=joints.FallOptions())
    energy: energy.EnergyOptions = static_field(default=energy.EnergyOptions())
    steady: steady.SteadyOptions = static_field(default=steady.SteadyOptions())
    cost: cost.CostConfig = static_field(default=cost.CostConfig())
    initial_height: str = static_field(default="stance")
    pipeline: str = static_field(default="fused")
    fused_stages: bool | str = static_field(default="auto")
    pushes: bool = static_field(default=False)
    terrain: bool = static_field(default=False)


PIPELINES = ("lean", "mjx", "fused")


@struct
class PhysParams:
    """Physical parameters (traced leaves; may be perturbed or batched).

    Attributes:
      muscle: muscle constants (Table II).
      contact: contact constants.
      limits: soft joint-limit constants.
      ground: ground plane.
    """

    muscle: muscle.MuscleParams
    contact: contact.ContactParams
    limits: joints.JointLimitParams
    ground: contact.Ground


def default_phys(dtype=jnp.float32, slope: float = 0.0, cross_slope: float = 0.0
                 ) -> PhysParams:
    """The paper's physical constants on a plane of the given slope [rad]."""
    return PhysParams(
        muscle=muscle.default_params(dtype),
        contact=contact.default_params(dtype),
        limits=joints.default_limit_params(dtype),
        ground=contact.ground_from_slope(slope, cross_slope, dtype),
    )


@struct
class Env:
    """Everything static about a simulation (closed over by entry points).

    Attributes:
      mx: MJX model. spec: static ids. cfg: SimConfig. table: parameter table.
      n_long, n_mid, n_short: delay-line lengths [steps].
    """

    mx: mjx.Model
    spec: model.ModelSpec = static_field()
    cfg: SimConfig = static_field()
    table: params_lib.ParamTable = static_field()
    n_long: int = static_field()
    n_mid: int = static_field()
    n_short: int = static_field()
    tree: rigid.Tree | None = static_field(default=None)


def make_env(cfg: SimConfig = SimConfig(), mjcf=model.DEFAULT_MJCF,
             table: params_lib.ParamTable | None = None) -> Env:
    """Load the MJCF and build the static environment for ``cfg``."""
    if not cfg.dt > 0:
        raise ValueError(f"dt must be positive, got {cfg.dt}")
    if cfg.pipeline not in PIPELINES:
        raise ValueError(f"pipeline must be one of {PIPELINES}, got {cfg.pipeline!r}")
    if cfg.fused_stages not in (True, False, "auto"):
        raise ValueError(f"fused_stages must be true, false or 'auto', got {cfg.fused_stages!r}")
    if cfg.cost.v_schedule:
        cost.check_schedule(cfg.cost.v_schedule)
    if cfg.stance_leg not in constants.SIDES:
        raise ValueError(f"stance_leg must be 'l' or 'r', got {cfg.stance_leg!r}")
    m = model.load_mj_model(mjcf, dt=cfg.dt)
    if cfg.pipeline in ("lean", "fused"):
        dynamics.check_lean(m)
    ro = cfg.reflex
    return Env(
        mx=model.put_model(m),
        spec=model.make_spec(m),
        cfg=cfg,
        table=table or params_lib.default_table(),
        n_long=delay.n_steps(ro.delay_long, cfg.dt),
        n_mid=delay.n_steps(ro.delay_mid, cfg.dt),
        n_short=delay.n_steps(ro.delay_short, cfg.dt),
        tree=rigid.Tree(m, dynamics.fused_stages(cfg)) if cfg.pipeline == "fused" else None,
    )


@struct
class SimState:
    """State of one walker.

    Attributes:
      data: mjx.Data (qpos (15,), qvel (14,), ...).
      muscle: activations and CE lengths (2, 9).
      contact: friction state of the 8 virtual points.
      reflex: controller memory.
      buf_long, buf_mid, buf_short: delay lines (n, 2, k).
      steady: heel-strike tracker.
      i: step counter.
      alive: 1.0 until the walker falls or diverges (the state is then frozen).
      fall_time: time of the fall [s] (duration if it never fell).
      energy: metabolic energy E_M so far [J].
      com0: (3,) initial COM [m]; h0: initial trunk COM height [m].
      shaping: (6,) time integrals of the search-shaping rates
        (:func:`reflex_mjx.cost.shaping_rates`) over the walked time.
      push: (9,) the walker's force pulse on the trunk COM and what it did
        (``PUSH_FIELDS``: force forward, left, up in the trunk's heading frame
        [N], start and end time [s], the COM (x, y) when it started [m], the
        largest lateral COM excursion from there [m], the heel strikes before
        it); zeros: no push. Applied only with ``SimConfig.pushes``.
      terrain: (7,) the walker's ground (:data:`reflex_mjx.contact.TERRAIN_FIELDS`);
        used only with ``SimConfig.terrain``.
      marks: (max(1, K),) the forward COM position [m] at each of the K times of
        the cost's v_tgt schedule (``cost.v_schedule``; zeros without one).
    """

    data: mjx.Data
    muscle: muscle.MuscleState
    contact: contact.ContactState
    reflex: reflex.ReflexState
    buf_long: Array
    buf_mid: Array
    buf_short: Array
    steady: steady.SteadyState
    i: Array
    alive: Array
    fall_time: Array
    energy: Array
    com0: Array
    h0: Array
    shaping: Array
    push: Array
    terrain: Array
    marks: Array


# SimState.push, by index
PUSH_FIELDS = ("f_forward", "f_left", "f_up", "t_start", "t_end", "com_x0", "com_y0",
               "max_lateral", "strikes0")


# ---------------------------------------------------------------------------
# kinematics helpers
# ---------------------------------------------------------------------------
def _trunk_angles(d: mjx.Data, spec: model.ModelSpec):
    """Trunk pitch (forward lean +), roll toward the left (+), their rates, and
    the heading frame (forward f, left l) [rad, rad/s]."""
    R = d.xmat[spec.trunk_body]
    u = R[:, 2]  # trunk long axis (hips -> trunk COM)
    fx, fy = R[0, 0], R[1, 0]
    nf = jnp.sqrt(fx * fx + fy * fy + 1e-12)
    f = jnp.stack([fx / nf, fy / nf, jnp.zeros_like(fx)])
    left = jnp.stack([-f[1], f[0], jnp.zeros_like(fx)])
    w = d.cvel[spec.trunk_body, :3]
    pitch = jnp.arctan2(vec.dot(u, f), u[2])
    roll = jnp.arctan2(vec.dot(u, left), u[2])
    return pitch, vec.dot(w, left), roll, -vec.dot(w, f), f, left


def _push(push: Array, f: Array, com: Array, t: Array) -> tuple[Array, Array]:
    """The trunk force of this step [N, world frame] and the updated push record
    (:data:`PUSH_FIELDS`): the pulse acts while t_start <= t < t_end, in the
    trunk's heading frame of the moment (forward ``f``, as :func:`_trunk_angles`);
    the COM (``com``, x and y) is remembered until the pulse starts, and from then
    on its largest distance across the heading."""
    left = jnp.stack([-f[1], f[0], jnp.zeros_like(f[0])])
    up = jnp.asarray([0.0, 0.0, 1.0], f.dtype)
    on = (t >= push[3]) & (t < push[4])
    force = jnp.where(on, push[0] * f + push[1] * left + push[2] * up, 0.0)
    started = t >= push[3]
    c0 = jnp.where(started, push[5:7], com)
    lat = jnp.abs(vec.dot(com - c0, left[:2]))
    mx = jnp.where(started, jnp.maximum(push[7], lat), 0.0)
    return force, jnp.concatenate([push[:5], c0, mx[None], push[8:]])


def mtu_lengths(d: mjx.Data, mp: muscle.MuscleParams) -> Array:
    """(2, 9) muscle-tendon lengths [m] at the joint angles of ``d``."""
    return muscle.mtu_length_and_arms(_leg_angles(d)[0], mp)[0]


def _leg_angles(d: mjx.Data):
    q = d.qpos[constants.QPOS_HINGE0:].reshape(2, 4)
    qd = d.qvel[constants.QVEL_HINGE0:].reshape(2, 4)
    return joints.to_paper_angles(q), joints.to_paper_rates(qd)


def _ids(env: Env):
    sp = env.spec
    c_sites = np.array(sp.center_sites)
    v_sites = np.array(sp.virtual_sites)
    feet = np.array(sp.foot_bodies)
    c_body = np.broadcast_to(feet[:, None], c_sites.shape)
    v_body = np.broadcast_to(feet[:, None, None], v_sites.shape)
    return c_sites, c_body, v_sites, v_body


# ---------------------------------------------------------------------------
# sensors
# ---------------------------------------------------------------------------
def _sensors(env: Env, d: mjx.Data, mus_out: muscle.MtuOutput, cout: contact.ContactOutput,
             phi: Array, phid: Array, foot_center: Array):
    """Current (undelayed) sensor samples of the three delay lines."""
    mi = constants.MUSCLE_INDEX
    F = mus_out.force
    lam = mus_out.l_ce_norm
    pitch, dpitch, roll_l, droll_l, f, left = _trunk_angles(d, env.spec)
    side = jnp.asarray(constants.SIDE_SIGN, d.qpos.dtype)
    load, _ = contact.safe_norm(cout.foot_force)
    stance = reflex.stance_flag(load, env.cfg.reflex)
    com, vcom = dynamics.com_pos_vel(d, env.spec)
    # lateral COM offset/velocity from the *other* foot, toward this leg's side
    other_foot = foot_center[::-1]
    d_com = vec.dot(com - other_foot, left) * side
    v_com = vec.dot(vcom, left) * side
    long_s = jnp.stack([F[:, mi["SOL"]], F[:, mi["GAS"]], lam[:, mi["TA"]]], -1)
    mid_s = jnp.stack([F[:, mi["VAS"]], phi[:, constants.KNEE], phid[:, constants.KNEE],
                       stance], -1)
    ones = jnp.ones(2, d.qpos.dtype)
    short = [  # 13 signals (15 with the COM swing placement): a fusible stack
        F[:, mi["HAM"]], F[:, mi["GLU"]], lam[:, mi["HFL"]], lam[:, mi["HAM"]], load,
        pitch * ones, dpitch * ones, roll_l * side, droll_l * side,
        phi[:, constants.HIP_ABD], phid[:, constants.HIP_ABD], d_com, v_com,
    ]
    if reflex.com_placement(env.cfg.reflex):
        # forward COM speed, and COM distance ahead of the other (stance) foot
        short += [vec.dot(vcom, f) * ones, vec.dot(com - other_foot, f)]
    short_s = rigid.stack(short, -1)
    return long_s, mid_s, short_s, load, com, f, pitch


# ---------------------------------------------------------------------------
# initial state
# ---------------------------------------------------------------------------
def initial_qpos(env: Env, p: dict) -> tuple[Array, Array]:
    """qpos (15,), qvel (14,) from the 9 initial conditions (spec F.3), trunk at z=0."""
    dtype = jnp.result_type(float)
    st = 1 if env.cfg.stance_leg == "r" else 0
    legs = [None, None]
    legs[st] = jnp.stack([p["q_abd_r"] if st == 1 else p["q_abd_l"], p["q_st_hip"],
                          p["q_st_knee"], p["q_st_ankle"]])
    sw = 1 - st
    legs[sw] = jnp.stack([p["q_abd_l"] if sw == 0 else p["q_abd_r"], p["q_sw_hip"],
                          p["q_sw_knee"], p["q_sw_ankle"]])
    qpos = jnp.concatenate([jnp.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], dtype),
                            legs[0].astype(dtype), legs[1].astype(dtype)])
    qvel = jnp.zeros(constants.NV, dtype).at[0].set(p["v_x0"])
    return qpos, qvel


def init_state(env: Env, pvec: Array, phys: PhysParams, terrain: Array | None = None
               ) -> SimState:
    """Initial state: feet placed per spec F.3, muscles per spec A.5.

    Args:
      env: static environment. pvec: (48,) parameters. phys: physical params.
      terrain: (7,) the walker's terrain row (``SimConfig.terrain``; None: level
        ground), on which the feet are placed.
    """
    p = params_lib.as_dict(pvec, env.table)
    mx, sp, cfg = env.mx, env.spec, env.cfg
    qpos, qvel = initial_qpos(env, p)
    d = mjx.make_data(mx, impl="jax")
    dtype = d.qpos.dtype
    qpos, qvel = qpos.astype(dtype), qvel.astype(dtype)
    d = d.replace(qpos=qpos, qvel=qvel)
    d = mjx.kinematics(mx, d)
    c_sites, _, v_sites, _ = _ids(env)
    row = jnp.asarray(contact.terrain_row() if terrain is None else terrain, dtype)
    h, nz = _heights(cfg, d.site_xpos[c_sites], phys, row)  # (2, 2)
    st = 1 if cfg.stance_leg == "r" else 0
    hs = h[st] if cfg.initial_height == "stance" else h.reshape(-1)
    nzs = nz[st] if cfg.initial_height == "stance" else nz.reshape(-1)
    # shift the trunk along z so that the chosen point touches the ground
    dz = -jnp.min(hs) / nzs[jnp.argmin(hs)]
    qpos = qpos.at[2].add(dz)
    d = d.replace(qpos=qpos)
    d = mjx.fwd_position(mx, d)
    d = mjx.fwd_velocity(mx, d)

    phi, phid = _leg_angles(d)
    l_mtu, _ = muscle.mtu_length_and_arms(phi, phys.muscle)
    mstate = muscle.MuscleState(
        act=jnp.full((2, constants.N_MUSCLES_PER_LEG), muscle.ACT_MIN, dtype),
        l_ce=muscle.equilibrium_l_ce(l_mtu, phys.muscle).astype(dtype),
    )
    mout = muscle.mtu_state_derivative(mstate.act, mstate.l_ce, l_mtu, phys.muscle, cfg.muscle)
    pv = d.site_xpos[v_sites]
    cstate = contact.init_state(pv)
    zero_out = contact.ContactOutput(
        force=jnp.zeros(pv.shape, dtype), normal=jnp.zeros(c_sites.shape, dtype),
        foot_force=jnp.zeros((2, 3), dtype), foot_moment=jnp.zeros(2, dtype),
        damping=jnp.zeros(c_sites.shape, dtype))
    foot_center = jnp.mean(d.site_xpos[c_sites], axis=1)
    long_s, mid_s, short_s, _, com, _, pitch = _sensors(
        env, d, mout, zero_out, phi, phid, foot_center)
    stance0 = jnp.zeros(2, dtype).at[st].set(1.0)
    mid_s = mid_s.at[:, reflex.MID.index("stance")].set(stance0)
    com0 = short_s[:, len(reflex.SHORT):] if reflex.com_placement(env.cfg.reflex) else None
    rstate = reflex.init_state(stance0, pitch, com0)
    z = jnp.zeros((), dtype)
    return SimState(
        data=d,
        muscle=mstate,
        contact=cstate,
        reflex=rstate,
        buf_long=delay.init(long_s, env.n_long),
        buf_mid=delay.init(mid_s, env.n_mid),
        buf_short=delay.init(short_s, env.n_short),
        steady=steady.init(stance0, 1 + 2 * len(model.LEG_EDGES), cfg.steady, dtype),
        i=jnp.zeros((), jnp.int32),
        alive=jnp.ones((), dtype),
        fall_time=z,
        energy=z,
        com0=com,
        h0=d.xipos[sp.trunk_body, 2],
        shaping=jnp.zeros(len(cost.SHAPING_TERMS), dtype),
        push=jnp.zeros(len(PUSH_FIELDS), dtype),
        terrain=row,
        marks=jnp.where(jnp.asarray(_mark_times(cfg), dtype) <= 0.0, com[0], 0.0),
    )


def _mark_times(cfg: SimConfig) -> tuple[float, ...]:
    """The times of the v_tgt schedule [s] (one that never comes without one)."""
    return tuple(t for t, _ in cfg.cost.v_schedule) or (math.inf,)


def _clearance(cfg: SimConfig, p: Array, phys: PhysParams, row: Array) -> Array:
    """Heights of points (..., 3) far from the ground [m] (the fall tests): over
    the batch's plane, or the walker's terrain (:func:`contact.terrain_height`)."""
    if cfg.terrain:
        return contact.terrain_height(p, row)
    return contact.height(p, phys.ground)


def _heights(cfg: SimConfig, p: Array, phys: PhysParams, row: Array
             ) -> tuple[Array, Array]:
    """Heights of points (..., 3) above the ground [m] and the z part of its
    normal there: the batch's plane, or with ``cfg.terrain`` the walker's terrain
    ``row``."""
    if cfg.terrain:
        h, n = contact.terrain_surface(p, row)
        return h, n[..., 2]
    h = contact.height(p, phys.ground)
    return h, jnp.broadcast_to(phys.ground.normal[2], h.shape)


# ---------------------------------------------------------------------------
# one step
# ---------------------------------------------------------------------------
@struct
class StepOutput:
    """Per-step signals available for recording.

    Attributes:
      grf: (2, 4) per foot (left, right) fx, fy, fz [N] and moment about the
        ground normal [N m], force of the ground on the foot (world frame).
      stim, act, force: (2, 9) stimulation, activation, MTU force [N].
      power: () total metabolic power [W].
      power_parts: (2, 9, 4) metabolic power per muscle split into
        :data:`reflex_mjx.energy.ENERGY_PARTS` [W].
      tau_lim: (2, 4) joint-stop torques (paper angles, + increases phi) [N m].
    """

    grf: Array
    stim: Array
    act: Array
    force: Array
    power: Array
    power_parts: Array
    tau_lim: Array


def step(env: Env, pvec: Array, phys: PhysParams, s: SimState, i: Array | None = None
         ) -> tuple[SimState, StepOutput]:
    """Advance one walker by one time step.

    Args:
      env: static environment. pvec: (48,) parameters. phys: physical params.
      s: current state.
      i: the step index ``s.i`` where the caller knows it for every walker of a
        batch at once (:func:`rollout` passes its loop index, which ``vmap``
        leaves unbatched, so the delay lines are read and written with one
        dynamic slice instead of a gather and a scatter per walker).

    Returns:
      (next state, signals of this step).
    """
    i = s.i if i is None else i
    delayed = (delay.read(s.buf_long, i), delay.read(s.buf_mid, i),
               delay.read(s.buf_short, i))
    new, out, (w_long, w_mid, w_short) = step_core(env, pvec, phys, s, delayed)
    new = new.replace(buf_long=delay.push(s.buf_long, i, w_long),
                      buf_mid=delay.push(s.buf_mid, i, w_mid),
                      buf_short=delay.push(s.buf_short, i, w_short))
    return new, out


def step_core(env: Env, pvec: Array, phys: PhysParams, s: SimState,
              delayed: tuple[Array, Array, Array]
              ) -> tuple[SimState, StepOutput, tuple[Array, Array, Array]]:
    """:func:`step` without the delay lines' memory: ``delayed`` holds the
    (long, mid, short) samples read for this step. Returns the next state with
    ``s``'s delay lines, the signals of the step, and the samples to store
    (the frozen sample again for a fallen walker). ``s``'s delay lines are not
    read, so they may be None (:mod:`reflex_mjx.kernels.scalar`).

    The kernel rule: this function (and everything it calls: muscles, contact,
    joint limits, the controller, the cost, the rigid-body pipeline) is the one
    source of every step kernel (C, CUDA, Triton), which evaluate its jaxpr
    element by element. So it must have **no traced indices** (no indexing,
    ``jnp.interp``, ``take`` or ``dynamic_slice`` with an index computed from
    the state; use ``jnp.where`` over the candidates) and **no** ``lax.cond``,
    ``lax.while_loop`` or ``lax.scan`` (use ``jnp.where`` on both branches and
    unrolled Python loops of static length). A change that breaks it fails at
    the kernels' trace with :class:`reflex_mjx.kernels.scalar.KernelRuleError`,
    naming the primitive and the line that added it (tests/test_kernel.py)."""
    p = params_lib.as_dict(pvec, env.table)
    sp, cfg = env.spec, env.cfg
    dt = cfg.dt
    d0 = s.data
    dtype = d0.qpos.dtype

    d, kin = dynamics.forward(env, d0)
    phi, phid = _leg_angles(d)

    # ---- ground contact (SG2013 Sec. II-B)
    c_sites, c_body, v_sites, v_body = _ids(env)
    pc, vc = dynamics.site_vel(d, sp, c_sites, c_body)
    pv, vv = dynamics.site_vel(d, sp, v_sites, v_body)
    surface = contact.terrain_surface(pc, s.terrain) if cfg.terrain else None
    cstate, cout = contact.forces(s.contact, pc, vc, pv, vv, phys.contact, phys.ground,
                                  cfg.contact, surface)
    feet = np.array(sp.foot_bodies)
    f_pts = cout.force.reshape(2, -1, 3)
    p_pts = pv.reshape(2, -1, 3)
    f_foot = jnp.sum(f_pts, axis=1)  # (2, 3) at the feet's COMs
    tau_foot = jnp.sum(jnp.cross(p_pts - d.xipos[feet][:, None, :], f_pts), axis=1)
    ankles = np.array([e[2] for e in sp.edge_sites])  # hip, knee, ankle, heel, ball
    shaping_on = cost.shaping_enabled(cfg.cost)
    if shaping_on or cfg.contact.legs != "none":  # not on the paper model's hot path
        p_ank, v_ank = dynamics.site_vel(d, sp, ankles, feet)
    shank_wrench = None
    if cfg.contact.legs == "ankles":  # leg-leg contact at the ankles (a foot-body force)
        f_leg = contact.leg_force(p_ank, v_ank, cfg.contact)
        f_foot = f_foot + f_leg
        tau_foot = tau_foot + jnp.cross(p_ank - d.xipos[feet], f_leg)
    elif cfg.contact.legs == "shanks":  # capsule contact of the shanks
        shanks = np.array(sp.shank_bodies)
        p_kn, v_kn = dynamics.site_vel(d, sp, np.array([e[1] for e in sp.edge_sites]), shanks)
        _, v_ank_sh = dynamics.site_vel(d, sp, ankles, shanks)
        f_sh, at = contact.shank_force(p_kn, v_kn, p_ank, v_ank_sh, cfg.contact)
        shank_wrench = (f_sh, jnp.cross(at - d.xipos[shanks], f_sh))
    elif cfg.contact.legs != "none":
        raise ValueError(f"unknown contact.legs option {cfg.contact.legs!r} "
                         "(none, ankles, shanks)")
    xfrc = jnp.zeros((sp.nbody, 6), dtype).at[feet].set(
        jnp.concatenate([f_foot, tau_foot], axis=-1))
    if shank_wrench is not None:
        xfrc = xfrc.at[np.array(sp.shank_bodies)].set(jnp.concatenate(shank_wrench, -1))

    # ---- muscles: geometry and force of the current state
    mp = phys.muscle
    l_mtu, arm = muscle.mtu_length_and_arms(phi, mp)
    mout = muscle.mtu_state_derivative(s.muscle.act, s.muscle.l_ce, l_mtu, mp, cfg.muscle)

    # ---- sensors through the delay lines (read slot i, then overwrite it)
    foot_center = jnp.mean(pc, axis=1)
    long_s, mid_s, short_s, load, com, heading, _ = _sensors(
        env, d, mout, cout, phi, phid, foot_center)
    trunk_force, push = None, s.push
    if cfg.pushes:  # the walker's force pulse on the trunk COM (scenario)
        trunk_force, push = _push(s.push, heading, com[:2], d0.time)
        xfrc = xfrc.at[sp.trunk_body, :3].set(trunk_force)
    long_d, mid_d, short_d = delayed

    # ---- reflex controller
    mi = constants.MUSCLE_INDEX
    stim, rstate, _ = reflex.stimulation(
        p, s.reflex, long_d, mid_d, short_d,
        mp.f_max[mi["HAB"]], mp.r0[mi["HAB"], constants.HIP_ABD],
        mp.f_max[mi["HAD"]], mp.r0[mi["HAD"], constants.HIP_ABD],
        sp.total_mass * constants.GRAVITY, cfg.reflex)

    # ---- muscle ODE (explicit Euler, optional substeps with l_mtu held)
    mstate, _ = muscle.step(s.muscle, stim, l_mtu, mp, dt / cfg.muscle_substeps, cfg.muscle)
    for _ in range(cfg.muscle_substeps - 1):
        mstate, _ = muscle.step(mstate, stim, l_mtu, mp, dt / cfg.muscle_substeps, cfg.muscle)

    # ---- metabolic power (Umberger 2003) of this step's muscle state
    f_ce = s.muscle.act * mp.f_max * mout.f_l * mout.f_v
    power = jnp.sum(energy.rate(stim, s.muscle.act, mout.l_ce_norm, mout.v_ce, mout.f_l,
                                f_ce, mp.f_max, mp.l_opt, mp.v_max, cfg.energy))
    power_parts = energy.rate_parts(stim, s.muscle.act, mout.l_ce_norm, mout.v_ce,
                                    mout.f_l, f_ce, mp.f_max, mp.l_opt, mp.v_max,
                                    cfg.energy)  # for records only (kernels drop it)

    # ---- joint torques: muscles + soft limits, one conversion to MuJoCo signs
    tau_lim, lim_damping = joints.limit_torque(phi, phid, phys.limits)
    tau_phi = muscle.paper_joint_torques(mout.force, arm) + tau_lim
    qfrc = vec.place(constants.NV, constants.QVEL_HINGE0,
                     joints.paper_torque_to_generalized(tau_phi).reshape(-1))
    damping = vec.place(constants.NV, constants.QVEL_HINGE0, lim_damping.reshape(-1))

    d = d.replace(qfrc_applied=qfrc, xfrc_applied=xfrc)
    normal = phys.ground.normal if surface is None else surface[1]
    d = dynamics.implicit_euler(env, d, pc, cout.damping, normal, damping, kin,
                                (f_foot, tau_foot), shank_wrench, trunk_force)

    # ---- gait bookkeeping and fall detection (on the state at the step start)
    t = d0.time
    contact_now = (load > cfg.steady.contact_threshold).astype(dtype)
    top = d.site_xpos[sp.trunk_top_site]
    legs = d.site_xpos[np.array(sp.edge_sites)]
    sstate = steady.update(s.steady, contact_now, top, legs, com[:2], t, dt, cfg.steady,
                           heading=heading[:2])
    if cfg.pushes:  # heel strikes before the push starts
        n0 = jnp.where(t < push[3], sstate.n_strikes.astype(dtype), push[8])
        push = jnp.concatenate([push[:8], n0[None]])
    seg_h = _clearance(cfg, legs[:, :2], phys, s.terrain)  # hips and knees
    trunk_h = _clearance(cfg, d.xipos[sp.trunk_body], phys, s.terrain)
    ok = (joints.joints_in_range(phi, cfg.fall)
          & (trunk_h >= cfg.fall.min_height_frac * s.h0)
          & vec.all_small(seg_h > cfg.fall.segment_clearance)
          & vec.all_small(jnp.isfinite(d.qpos)) & vec.all_small(jnp.isfinite(d.qvel))
          & jnp.isfinite(power))
    alive = s.alive * ok.astype(dtype)

    new = SimState(
        data=d, muscle=mstate, contact=cstate, reflex=rstate, buf_long=s.buf_long,
        buf_mid=s.buf_mid, buf_short=s.buf_short, steady=sstate, i=s.i + 1, alive=alive,
        fall_time=s.fall_time + dt * alive, energy=s.energy + dt * power * alive,
        com0=s.com0, h0=s.h0, shaping=s.shaping, push=push, terrain=s.terrain,
        marks=s.marks)
    if cfg.cost.v_schedule:  # the COM when each target speed begins
        tk = jnp.asarray(_mark_times(cfg), dtype)
        new = new.replace(marks=jnp.where((t < tk) & (t + dt >= tk), com[0], s.marks))
    if shaping_on:  # the search-shaping integrals (all zero with the paper's cost)
        rate = _shaping_rates(env, d, cout, tau_lim, p_ank, heading, phi, load,
                              s.steady.ground_time)
        new = new.replace(shaping=s.shaping + dt * rate * alive)
    # a fallen or diverged walker is frozen: its state stops changing (a delay
    # line then gets back the sample it just gave, so only one slot is selected)
    keep = alive > 0.5
    new = jax.tree.map(lambda a, b: jnp.where(keep, a, b), new, s)
    new = new.replace(alive=alive, i=s.i + 1)
    writes = (jnp.where(keep, long_s, long_d), jnp.where(keep, mid_s, mid_d),
              jnp.where(keep, short_s, short_d))
    grf = jnp.concatenate([cout.foot_force, cout.foot_moment[:, None]], axis=-1)
    out = StepOutput(grf=grf, stim=stim, act=s.muscle.act, force=mout.force, power=power,
                     power_parts=power_parts, tau_lim=tau_lim)
    return new, out, writes


def _shaping_rates(env: Env, d: mjx.Data, cout: contact.ContactOutput, tau_lim: Array,
                   p_ankle: Array, heading: Array, phi: Array, load: Array,
                   ground_time: Array) -> Array:
    """The search-shaping rates of this step (:func:`reflex_mjx.cost.shaping_rates`);
    the joint-stop term is the stops' torque |tau_lim| at the step's start, the ankle
    term the dorsiflexion at the step's start of legs whose foot load is at most the
    steady test's contact threshold (the trunk rates are those after the step), the
    vgrf term the vertical force of loaded feet against the human curve at their
    time since touchdown at the step's start, the knee term the knee flexion at the
    step's start of loaded legs."""
    left = jnp.stack([-heading[1], heading[0]])
    gap = vec.dot(p_ankle[0, :2] - p_ankle[1, :2], left)
    _, dpitch, _, droll, _, _ = _trunk_angles(d, env.spec)
    c = env.cfg.cost
    dorsi = swing = stance_time = knee = None  # rates left 0 (and free) with their weights 0
    if c.w_ankle != 0.0 or c.w_vgrf != 0.0 or c.w_knee != 0.0:
        swing = (load <= env.cfg.steady.contact_threshold).astype(phi.dtype)
    if c.w_ankle != 0.0 or c.w_knee != 0.0:
        q = joints.from_paper_angles(phi)
        dorsi = q[:, constants.ANKLE] if c.w_ankle != 0.0 else None
        knee = q[:, constants.KNEE] if c.w_knee != 0.0 else None
    if c.w_vgrf != 0.0:
        stance_time = ground_time
    return cost.shaping_rates(cout.foot_force[:, 2], jnp.abs(tau_lim), gap,
                              jnp.stack([dpitch, droll]),
                              env.spec.total_mass * constants.GRAVITY, c,
                              dorsiflexion=dorsi, swing=swing, stance_time=stance_time,
                              knee_flexion=knee)


# ---------------------------------------------------------------------------
# rollout and summaries
# ---------------------------------------------------------------------------
@struct
class Record:
    """Decimated trajectory (leading axis = record samples).

    Attributes:
      t: (n,) time [s]; qpos: (n, 15); qvel: (n, 14); com: (n, 3) [m];
      grf: (n, 2, 4) per-foot fx, fy, fz [N], mz [N m] (world frame);
      stim, act, force: (n, 2, 9); power: (n,) [W]; alive: (n,).
      power_parts: (n, 2, 9, 4) power per muscle and energy part [W].
      tau_lim: (n, 2, 4) joint-stop torques [N m].
    """

    t: Array
    qpos: Array
    qvel: Array
    com: Array
    grf: Array
    stim: Array
    act: Array
    force: Array
    power: Array
    alive: Array
    power_parts: Array | None = None
    tau_lim: Array | None = None


def _record(s: SimState, out: StepOutput, spec: model.ModelSpec) -> Record:
    d = s.data
    return Record(t=d.time, qpos=d.qpos, qvel=d.qvel, com=_com_of(d, spec), grf=out.grf,
                  stim=out.stim, act=out.act, force=out.force, power=out.power,
                  alive=s.alive, power_parts=out.power_parts, tau_lim=out.tau_lim)


def _com_of(d: mjx.Data, spec: model.ModelSpec) -> Array:
    mass = jnp.asarray(spec.body_mass, d.qpos.dtype)
    return jnp.sum(mass[:, None] * d.xipos, axis=0) / spec.total_mass


def summarize(env: Env, s: SimState, duration: float) -> dict:
    """Scalar outcomes of a finished rollout, including the eq. (6) cost.

    Returns a dict of arrays: fell, fall_time_s, t_walk, distance_m (2,),
    speed_mps (2,), energy_J, cot, steady, n_steady_steps, n_strikes,
    d_steady, v_avg (2,), cost, final_com (3,).
    """
    cfg = env.cfg
    d = s.data
    com = _com_of(mjx.kinematics(env.mx, d), env.spec)  # current qpos
    fell = s.alive < 0.5
    t_walk = s.fall_time
    disp = (com - s.com0)[:2]
    dist = jnp.sqrt(jnp.sum(disp**2) + 1e-12)
    st = s.steady
    steady_ok = (st.steady > 0.5) & ~fell
    span = jnp.maximum(t_walk - st.t_steady_start, 1e-3)
    v_avg = (com[:2] - st.com_steady_start) / span
    d_rep = steady.reported_d(st, cfg.steady)
    shaping = (cost.shaping_penalty(s.shaping, t_walk, cfg.cost)
               if cost.shaping_enabled(cfg.cost) else None)
    v_err = (cost.schedule_error(s.marks, com[0], t_walk, cfg.cost.v_schedule)
             if cfg.cost.v_schedule else None)
    cad_pen, cadence = (cost.cadence_penalty(st.n_strikes.astype(t_walk.dtype), t_walk,
                                             cfg.cost)
                        if cfg.cost.w_cadence else (None, None))
    j, terms = cost.total(fell, t_walk, steady_ok, d_rep, v_avg, s.energy, dist,
                          env.spec.total_mass, cfg.cost, displacement=disp,
                          shaping=shaping, v_err=v_err, cadence_pen=cad_pen)
    return {
        "fell": fell,
        "fall_time_s": jnp.where(fell, t_walk, jnp.nan),
        "t_walk": t_walk,
        "distance_m": disp,
        "speed_mps": disp / jnp.maximum(t_walk, 1e-3),
        "energy_J": s.energy,
        "cot": terms["cot"],
        "steady": steady_ok,
        "n_steady_steps": st.streak,
        "n_strikes": st.n_strikes,
        "d_steady": d_rep,
        "v_avg": v_avg,
        "cost": j,
        "final_com": com,
        "shaping": terms["shaping"],
        "shaping_means": s.shaping / jnp.maximum(t_walk, 1e-3),
        **(_push_outcomes(s, steady_ok) if cfg.pushes else {}),
        **({"schedule_speed_error_mps": terms["v_err"]} if cfg.cost.v_schedule else {}),
        **({"cadence_spm": cadence} if cfg.cost.w_cadence else {}),
    }


def _push_outcomes(s: SimState, steady_ok: Array) -> dict:
    """What a push did: the largest lateral COM excursion after it started [m], and
    the heel strikes between it and the final steady streak (NaN where the walker
    is not steady at the end)."""
    st = s.steady
    after = st.n_strikes.astype(s.push.dtype) - s.push[8] - st.streak.astype(s.push.dtype)
    return {"push_max_lateral_m": s.push[7],
            "recovery_steps": jnp.where(steady_ok, jnp.maximum(after, 0.0), jnp.nan)}


def n_steps_for(duration: float, dt: float) -> int:
    """Number of steps of a duration [s] (validated)."""
    if not (isinstance(duration, int | float) and math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a positive number of seconds, got {duration}")
    return max(1, int(round(duration / dt)))


def rollout(env: Env, pvec: Array, phys: PhysParams, n_steps: int, record_every: int = 0,
            unroll: int = 1) -> tuple[SimState, Record | None]:
    """Simulate one walker for ``n_steps`` steps with ``lax.scan``.

    Args:
      env: static environment; pvec: (48,) parameters; phys: physical params.
      n_steps: number of steps (static).
      record_every: 0 = no trajectory; k > 0 = record every k-th step.
      unroll: scan unroll factor.

    Returns:
      (final state, Record with n_steps // record_every samples or None).
    """
    return advance(env, pvec, phys, init_state(env, pvec, phys), n_steps, record_every,
                   unroll=unroll)


def advance(env: Env, pvec: Array, phys: PhysParams, s: SimState, n_steps: int,
            record_every: int = 0, first: Array | int = 0, unroll: int = 1
            ) -> tuple[SimState, Record | None]:
    """:func:`rollout` from the state ``s``, whose steps are ``first`` ..
    ``first + n_steps - 1`` of the walk (``first`` may be traced: a long walk in
    chunks compiles one chunk). Returns (state, Record of every ``record_every``-th
    step, or None where it records none)."""

    def body(s, i):  # i: the step index, shared by every walker of a vmapped batch
        return step(env, pvec, phys, s, i)

    def steps(start, n):
        return jnp.arange(n, dtype=jnp.int32) + start

    def plain(s, start, n):
        s, _ = jax.lax.scan(lambda c, i: (body(c, i)[0], None), s, steps(start, n),
                            unroll=unroll)
        return s

    n_rec, rest = divmod(n_steps, record_every) if record_every > 0 else (0, n_steps)
    if n_rec == 0:
        return plain(s, first, n_steps), None

    def block(s, k):
        s, outs = jax.lax.scan(body, s, steps(first + k * record_every, record_every),
                               unroll=unroll)
        last = jax.tree.map(lambda a: a[-1], outs)
        return s, _record(s, last, env.spec)

    s, rec = jax.lax.scan(block, s, jnp.arange(n_rec, dtype=jnp.int32))
    if rest:
        s = plain(s, first + n_rec * record_every, rest)
    return s, rec


def evaluate(env: Env, pvec: Array, phys: PhysParams, n_steps: int, unroll: int = 1) -> dict:
    """Rollout summary of one walker (no trajectory); vmap this over a population."""
    s, _ = rollout(env, pvec, phys, n_steps, 0, unroll)
    return summarize(env, s, n_steps * env.cfg.dt)


def with_options(cfg: SimConfig, **overrides) -> SimConfig:
    """``dataclasses.replace`` that also reaches into the option structs:
    ``with_options(cfg, dt=1e-3, **{"reflex.glu_factor": 0.7})``."""
    top, nested = {}, {}
    for k, v in overrides.items():
        if "." in k:
            a, b = k.split(".", 1)
            nested.setdefault(a, {})[b] = v
        else:
            top[k] = v
    for a, kv in nested.items():
        sub = getattr(cfg, a, None)
        if sub is None or not dataclasses.is_dataclass(sub):
            raise ValueError(f"unknown option group {a!r}")
        for b in kv:
            if b not in {f.name for f in dataclasses.fields(sub)}:
                raise ValueError(f"unknown option {a}.{b}")
        top[a] = dataclasses.replace(sub, **kv)
    for k in top:
        if k not in {f.name for f in dataclasses.fields(cfg)}:
            raise ValueError(f"unknown option {k!r}")
    return dataclasses.replace(cfg, **top)
