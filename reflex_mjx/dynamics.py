"""The rigid-body pipelines of the step: kinematics and dynamics of the tree, the
generalized forces of the foot and shank wrenches, and the semi-implicit Euler step
with the stiff contact and joint-stop damping taken implicitly.

Three pipelines compute the same quantities (:class:`reflex_mjx.sim.SimConfig`'s
``pipeline``): "fused" (the default) with :mod:`reflex_mjx.rigid`, the tree unrolled
into scalar arithmetic with the model's constants baked in; "lean" with the MJX
stages the model needs; "mjx" with MJX's full ``fwd_position``/``fwd_velocity`` (the
reference). ``env`` is a :class:`reflex_mjx.sim.Env`.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from reflex_mjx import constants, model, rigid
from reflex_mjx.model import mjx
from reflex_mjx.types import Array


def fused_stages(cfg) -> bool:
    if cfg.fused_stages == "auto":
        return jax.default_backend() == "cpu"
    return bool(cfg.fused_stages)


def check_lean(m) -> None:
    """The lean pipeline skips MuJoCo's passive forces, tendons, actuators and
    constraints; refuse a model that has any of them."""
    bad = []
    if np.any(m.dof_damping) or np.any(m.jnt_stiffness) or np.any(m.dof_frictionloss):
        bad.append("joint damping/stiffness/friction")
    if m.ntendon or m.nu or m.neq:
        bad.append("tendons/actuators/equalities")
    if np.any(m.jnt_limited) or np.any(m.geom_contype | m.geom_conaffinity):
        bad.append("joint limits or colliding geoms")
    if np.any(m.body_gravcomp) or m.opt.density or m.opt.viscosity:
        bad.append("gravity compensation or fluid forces")
    if bad:
        raise ValueError("pipelines 'lean' and 'fused' need a model without "
                         + ", ".join(bad) + "; use pipeline='mjx'")


def site_vel(d: mjx.Data, spec: model.ModelSpec, sites: np.ndarray, bodies: np.ndarray
              ) -> tuple[Array, Array]:
    """World positions and linear velocities of sites (MuJoCo FRAMELINVEL formula)."""
    pos = d.site_xpos[sites]
    cvel = d.cvel[bodies]
    off = pos - d.subtree_com[spec.trunk_body]  # every body's root is the trunk
    vel = cvel[..., 3:] - jnp.cross(off, cvel[..., :3])
    return pos, vel


def com_pos_vel(d: mjx.Data, spec: model.ModelSpec) -> tuple[Array, Array]:
    mass = jnp.asarray(spec.body_mass[1:], d.qpos.dtype)
    xi = d.xipos[1:]
    cvel = d.cvel[1:]
    com = d.subtree_com[spec.trunk_body]
    v = cvel[:, 3:] - jnp.cross(xi - com, cvel[:, :3])
    return com, jnp.sum(mass[:, None] * v, axis=0) / spec.total_mass


def forward(env, d: mjx.Data) -> tuple[mjx.Data, rigid.Kin | None]:
    """Position- and velocity-dependent quantities of the rigid bodies (and, for
    the fused pipeline, their scalar form)."""
    mx = env.mx
    if env.cfg.pipeline == "mjx":
        return mjx.fwd_velocity(mx, mjx.fwd_position(mx, d)), None
    if env.cfg.pipeline == "fused":
        kin = rigid.forward(env.tree, d.qpos, d.qvel)
        return d.replace(**rigid.arrays(kin, d.qpos.dtype)), kin
    d = mjx.kinematics(mx, d)
    d = mjx.com_pos(mx, d)
    d = mjx.crb(mx, d)
    d = mjx.com_vel(mx, d)
    return mjx.rne(mx, d), None


def point_jacp(d: mjx.Data, spec: model.ModelSpec, points: Array) -> Array:
    """Translational Jacobians (..., nv, 3) of world points (..., 3) on a body that
    every dof moves (mask the dofs that do not move it); cdof is (nv, 6) [rot, lin]
    at the subtree COM of the root."""
    cdof = d.cdof
    off = points[..., None, :] - d.subtree_com[spec.trunk_body]
    return cdof[:, 3:] + jnp.cross(cdof[:, :3], off)


def foot_wrench_qfrc(env, d: mjx.Data, force: Array, torque: Array,
                      bodies: tuple | None = None, dofs: tuple | None = None) -> Array:
    """Generalized force of a (2, 3) force and (2, 3) torque on the feet (or on
    ``bodies`` with dof masks ``dofs``), applied at their COMs (J_p^T f + J_r^T tau
    with static dof masks)."""
    sp = env.spec
    bodies = np.array(sp.foot_bodies if bodies is None else bodies)
    jacp = point_jacp(d, sp, d.xipos[bodies])  # (2, nv, 3)
    mask = jnp.asarray(sp.foot_dofs if dofs is None else dofs, d.qpos.dtype)[:, :, None]
    q = jnp.sum(jacp * mask * force[:, None, :], axis=-1)
    q = q + jnp.sum(d.cdof[None, :, :3] * mask * torque[:, None, :], axis=-1)
    return jnp.sum(q, axis=0)


def implicit_euler(env, d: mjx.Data, p_center: Array, c_contact: Array,
                    normal: Array, joint_damping: Array, kin: rigid.Kin | None,
                    foot_wrench: tuple[Array, Array],
                    shank_wrench: tuple[Array, Array] | None = None,
                    trunk_force: Array | None = None) -> mjx.Data:
    """Semi-implicit Euler with the stiff damping terms taken implicitly.

    Solves (M + dt D) qacc = qfrc_smooth, where D = diag(joint-stop damping)
    + sum_k c_k (J_k^T n)(J_k^T n)^T over the lumped contacts (normal damping
    c_k along the ground normal n, J_k the point Jacobian; ``normal`` is (3,), or
    (2, 2, 3) with a normal per lumped contact on a walker's terrain), then advances with
    MuJoCo's Euler step (whose own damping solve is disabled in the MJCF).
    With D = 0 this is exactly mjx.forward + mjx.euler (no constraints).
    ``foot_wrench`` is the (force, torque) that ``d.xfrc_applied`` holds for the
    feet, which the lean and fused pipelines apply directly (the mjx pipeline
    accumulates ``d.xfrc_applied``); ``shank_wrench`` likewise for the shanks
    (leg contact), None when there is none; ``trunk_force`` (3,) a force on the
    trunk's COM (a push), None when there is none.
    """
    mx, sp = env.mx, env.spec
    dt = env.cfg.dt
    if env.cfg.pipeline == "mjx":
        qfrc = (d.qfrc_passive - d.qfrc_bias + d.qfrc_actuator + d.qfrc_applied
                + mjx.xfrc_accumulate(mx, d))
    else:  # lean and fused: no passive or actuator forces (checked in make_env)
        # (force, torque, bodies, dof masks) of every body wrench; None: the feet
        wrenches = [(*foot_wrench, None, None)]
        if shank_wrench is not None:
            wrenches.append((*shank_wrench, sp.shank_bodies, sp.shank_dofs))
        if trunk_force is not None:
            wrenches.append((*_trunk_wrench(trunk_force), (sp.trunk_body,), _trunk_dofs(env)))
        to_q = (functools.partial(fused_foot_qfrc, env, kin) if kin is not None
                else functools.partial(foot_wrench_qfrc, env, d))
        qfrc = d.qfrc_applied - d.qfrc_bias + to_q(*wrenches[0])
        for w in wrenches[1:]:
            qfrc = qfrc + to_q(*w)
        if kin is not None:
            return fused_euler(env, d, kin, qfrc, p_center, c_contact, normal, joint_damping)
    # point Jacobians of the 4 lumped contact centres, projected on n: (2, 2, nv)
    jacp = point_jacp(d, sp, p_center)
    mask = jnp.asarray(sp.foot_dofs, d.qpos.dtype)[:, None, :, None]
    nrm = normal if normal.ndim == 1 else normal[:, :, None, :]
    g = jnp.sum(jacp * mask * nrm, axis=-1)
    D = jnp.diag(joint_damping) + jnp.einsum("fc,fci,fcj->ij", c_contact, g, g)
    A = mjx.full_m(mx, d) + dt * D
    qacc = jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(A), qfrc)
    d = d.replace(qfrc_smooth=qfrc, qacc_smooth=qacc, qacc=qacc)
    return mjx.euler(mx, d)


def _trunk_wrench(force: Array) -> tuple[Array, Array]:
    """A (3,) force at the trunk COM as the (1, 3) force and torque of one body."""
    return force[None], jnp.zeros((1, 3), force.dtype)


def _trunk_dofs(env) -> tuple:
    """The dofs that move the trunk: those of the root's free joint."""
    return (tuple(1.0 if i < constants.QVEL_HINGE0 else 0.0 for i in range(env.mx.nv)),)


def fused_foot_qfrc(env, kin: rigid.Kin, force: Array, torque: Array,
                     bodies: tuple | None = None, dofs: tuple | None = None) -> Array:
    """:func:`foot_wrench_qfrc` in scalar form: the wrenches moved to the
    root's subtree COM c (torque + (x_body - c) x force), then cdof^T wrench for
    the dofs that move each body."""
    t, sp = env.tree, env.spec
    bodies = sp.foot_bodies if bodies is None else bodies
    dofs = sp.foot_dofs if dofs is None else dofs
    c = kin.subtree_com[sp.trunk_body]
    q = [0.0] * t.nv
    for f, b in enumerate(bodies):
        F = (force[f, 0], force[f, 1], force[f, 2])
        T = rigid.vadd((torque[f, 0], torque[f, 1], torque[f, 2]),
                       rigid.cross(rigid.vsub(kin.xipos[b], c), F))
        for i in range(t.nv):
            if dofs[f][i]:
                ang, lin = kin.cdof[i]
                q[i] = rigid.add(q[i], rigid.add(rigid.dot(lin, F), rigid.dot(ang, T)))
    return rigid.stack([jnp.asarray(v, force.dtype) for v in q])


def fused_euler(env, d: mjx.Data, kin: rigid.Kin, qfrc: Array, p_center: Array,
                 c_contact: Array, normal: Array, joint_damping: Array) -> mjx.Data:
    """:func:`implicit_euler` in scalar form: A = M + dt D assembled on the tree's
    sparsity pattern (the contact terms only couple dofs that move the foot,
    which are ancestors of one another), solved by L^T D L, then Euler."""
    t, sp, dt = env.tree, env.spec, env.cfg.dt
    A = dict(kin.M)
    for i in range(constants.QVEL_HINGE0, t.nv):
        A[(i, i)] = A[(i, i)] + dt * joint_damping[i]
    c = kin.subtree_com[sp.trunk_body]
    for f in range(2):
        dofs = [i for i in range(t.nv) if sp.foot_dofs[f][i]]
        for k in range(p_center.shape[1]):
            nk = normal if normal.ndim == 1 else normal[f, k]
            n = (nk[0], nk[1], nk[2])
            off = rigid.vsub((p_center[f, k, 0], p_center[f, k, 1], p_center[f, k, 2]), c)
            g = {i: rigid.dot(rigid.vadd(kin.cdof[i][1], rigid.cross(kin.cdof[i][0], off)), n)
                 for i in dofs}
            w = dt * c_contact[f, k]
            for i in dofs:
                wi = w * g[i]
                for j in t.ancestors(i):
                    A[(i, j)] = A[(i, j)] + wi * g[j]
    qacc = rigid.solve(t, A, [qfrc[i] for i in range(t.nv)])
    qpos, qvel = rigid.integrate(t, d.qpos, d.qvel, qacc, dt)
    qacc = rigid.stack(qacc)
    return d.replace(qfrc_smooth=qfrc, qacc_smooth=qacc, qacc=qacc, qpos=qpos, qvel=qvel,
                     time=d.time + dt)
