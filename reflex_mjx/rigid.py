"""Fused rigid-body dynamics of a kinematic tree, written as scalar arithmetic.

The ``pipeline="fused"`` option of :class:`reflex_mjx.sim.SimConfig` uses this
module instead of MJX's kinematics / com_pos / crb / com_vel / rne stages and
its dense mass-matrix solve. It computes the same quantities, in MuJoCo's
conventions (spatial vectors [rotation, translation] in a world-aligned frame
at the subtree COM of the root body), from the arrays of an ``mujoco.MjModel``:

* forward kinematics of the bodies and sites (free and hinge joints),
* subtree centres of mass, the motion subspaces ``cdof`` and body velocities
  ``cvel``,
* the joint-space inertia M by the composite-rigid-body algorithm,
* the bias force C(q, qd) qd + g(q) by recursive Newton-Euler,
* the tree-sparse L^T D L factorisation of (M + extra) and its solve,
* MuJoCo's semi-implicit Euler position update.

Everything is unrolled over the bodies and dofs at trace time, and each
quantity is a scalar (a 0-d array per walker), so under ``vmap`` every
operation is an element-wise operation on a (batch,) vector. Model constants
(offsets, masses, inertias, axes) are baked in as Python floats and products
with structural zeros are dropped while tracing.

How XLA compiles it decides the speed. On GPUs its own fusion of the whole
program is fastest. On CPU it re-computes shared scalar chains inside every
consumer (26.8 us per walker-step against 11.2 for MJX's stages), so the code
is cut into stages (tree levels, elimination groups), each stacked behind an
optimisation barrier (:func:`materialize`), with stacks built from
concatenates of at most 8 operands, the widest XLA:CPU fuses with their
producers (7.2 us; benchmarks/RESULTS.md). ``Tree(m, stages=...)`` picks.

Limits: free joints (on bodies attached to the world) and hinge joints only;
the model constants are static, so gradients with respect to them or a batch
of different models need ``pipeline="mjx"``.
"""

from __future__ import annotations

import numpy as np

import jax
import jax.numpy as jnp

from reflex_mjx.types import Array

# ---------------------------------------------------------------------------
# scalar algebra with constant folding (Python floats are constants)
# ---------------------------------------------------------------------------


def _const(x) -> bool:
    return isinstance(x, float)


def materialize(x, on: bool = True):
    """Stack the traced scalars of a nested tuple/list/dict into one array behind
    an optimisation barrier and hand them back as slices of it.

    This is a stage boundary: XLA computes the stage in one or two kernels and
    does not re-compute (duplicate) its expressions inside every later consumer,
    which it would otherwise do for cheap scalar chains. Differentiable (the
    barrier is an identity). Laying the stage array out (value, batch) with a
    ``custom_vmap`` rule instead of vmap's (batch, value) measured no faster
    on CPU and compiled 20 % slower."""
    if not on:
        return x
    leaves, treedef = jax.tree.flatten(x)
    idx = [k for k, v in enumerate(leaves) if not _const(v)]
    if not idx:
        return x
    arr = jax.lax.optimization_barrier(stack([leaves[k] for k in idx]))
    for n, k in enumerate(idx):
        leaves[k] = arr[n]
    return jax.tree.unflatten(treedef, leaves)


def add(a, b):
    if _const(a) and a == 0.0:
        return b
    if _const(b) and b == 0.0:
        return a
    return a + b


def sub(a, b):
    if _const(b) and b == 0.0:
        return a
    if _const(a) and a == 0.0:
        return -b
    return a - b


def mul(a, b):
    if (_const(a) and a == 0.0) or (_const(b) and b == 0.0):
        return 0.0
    if _const(a) and a == 1.0:
        return b
    if _const(b) and b == 1.0:
        return a
    if _const(a) and a == -1.0:
        return -b
    if _const(b) and b == -1.0:
        return -a
    return a * b


def sum_(*xs):
    out = 0.0
    for x in xs:
        out = add(out, x)
    return out


def vadd(a, b):
    return tuple(add(x, y) for x, y in zip(a, b))


def vsub(a, b):
    return tuple(sub(x, y) for x, y in zip(a, b))


def vscale(s, a):
    return tuple(mul(s, x) for x in a)


def dot(a, b):
    return sum_(*(mul(x, y) for x, y in zip(a, b)))


def cross(a, b):
    return (sub(mul(a[1], b[2]), mul(a[2], b[1])),
            sub(mul(a[2], b[0]), mul(a[0], b[2])),
            sub(mul(a[0], b[1]), mul(a[1], b[0])))


def matvec(R, v):
    return tuple(dot(R[i], v) for i in range(3))


def matmul(A, B):
    return tuple(tuple(sum_(*(mul(A[i][k], B[k][j]) for k in range(3))) for j in range(3))
                 for i in range(3))


def col(R, j):
    return (R[0][j], R[1][j], R[2][j])


_I3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
_Z3 = (0.0, 0.0, 0.0)


def _c(x) -> float:
    """A model constant as a Python float (0.0 for tiny round-off)."""
    x = float(x)
    return 0.0 if abs(x) < 1e-15 else x


def quat_to_mat(q):
    w, x, y, z = q
    return ((sub(add(mul(w, w), mul(x, x)), add(mul(y, y), mul(z, z))),
             mul(2.0, sub(mul(x, y), mul(w, z))), mul(2.0, add(mul(x, z), mul(w, y)))),
            (mul(2.0, add(mul(x, y), mul(w, z))),
             sub(add(mul(w, w), mul(y, y)), add(mul(x, x), mul(z, z))),
             mul(2.0, sub(mul(y, z), mul(w, x)))),
            (mul(2.0, sub(mul(x, z), mul(w, y))), mul(2.0, add(mul(y, z), mul(w, x))),
             sub(add(mul(w, w), mul(z, z)), add(mul(x, x), mul(y, y)))))


def _const_quat_mat(q) -> tuple:
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q)
    return quat_to_mat(tuple(_c(v) for v in q))


def axis_angle_mat(axis, c, s):
    """Rotation by angle theta (c = cos, s = sin) about a constant unit axis."""
    a = [_c(v) for v in axis]
    skew = ((0.0, -a[2], a[1]), (a[2], 0.0, -a[0]), (-a[1], a[0], 0.0))
    rows = []
    for i in range(3):
        row = []
        for j in range(3):
            aa = _c(a[i] * a[j])
            if i == j:
                row.append(add(aa, mul(_c(1.0 - aa), c)))
            else:
                row.append(add(sub(aa, mul(aa, c)), mul(skew[i][j], s)))
        rows.append(tuple(row))
    return tuple(rows)


# spatial vectors: (rot (3,), lin (3,))
def cross_motion(v, m):
    w, u = v
    a, b = m
    return cross(w, a), vadd(cross(w, b), cross(u, a))


def cross_force(v, f):
    w, u = v
    n, F = f
    return vadd(cross(w, n), cross(u, F)), cross(w, F)


def sdot(a, b):
    return add(dot(a[0], b[0]), dot(a[1], b[1]))


def sadd(a, b):
    return vadd(a[0], b[0]), vadd(a[1], b[1])


def sscale(s, a):
    return vscale(s, a[0]), vscale(s, a[1])


def inert_mul(I, v):
    """Spatial inertia (I3 sym 3x3 about the reference point, h = m r, m) times a
    motion (w, u): (I w + h x u, m u - h x w)."""
    Ir, h, m = I
    w, u = v
    return vadd(matvec(Ir, w), cross(h, u)), vsub(vscale(m, u), cross(h, w))


def inert_add(A, B):
    return (tuple(vadd(A[0][i], B[0][i]) for i in range(3)), vadd(A[1], B[1]),
            add(A[2], B[2]))


# ---------------------------------------------------------------------------
# the model as static tables
# ---------------------------------------------------------------------------
class Tree:
    """Static description of an MJCF tree, read once from an ``mujoco.MjModel``."""

    def __init__(self, m, stages: bool = True):
        import mujoco

        self.stages = stages

        free, hinge = int(mujoco.mjtJoint.mjJNT_FREE), int(mujoco.mjtJoint.mjJNT_HINGE)
        bad = []
        for j in range(m.njnt):
            t = int(m.jnt_type[j])
            if t == hinge:
                continue
            if t == free and m.body_parentid[m.jnt_bodyid[j]] == 0:
                continue
            bad.append(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or str(j))
        if bad:
            raise ValueError("pipeline='fused' supports hinge joints and free joints of "
                             "root bodies only; unsupported: " + ", ".join(bad)
                             + "; use pipeline='lean' or 'mjx'")
        self.nbody, self.nv, self.nq, self.nsite = m.nbody, m.nv, m.nq, m.nsite
        self.parent = [int(p) for p in m.body_parentid]
        self.rootid = [int(r) for r in m.body_rootid]
        self.body_pos = [tuple(_c(v) for v in p) for p in m.body_pos]
        self.body_R = [_const_quat_mat(q) for q in m.body_quat]
        self.ipos = [tuple(_c(v) for v in p) for p in m.body_ipos]
        self.iR = [_const_quat_mat(q) for q in m.body_iquat]
        self.mass = [_c(v) for v in m.body_mass]
        self.inertia = [tuple(_c(v) for v in i) for i in m.body_inertia]
        self.joints = [[] for _ in range(m.nbody)]
        for j in range(m.njnt):
            self.joints[int(m.jnt_bodyid[j])].append(dict(
                free=int(m.jnt_type[j]) == free, qadr=int(m.jnt_qposadr[j]),
                dadr=int(m.jnt_dofadr[j]), axis=tuple(_c(v) for v in m.jnt_axis[j]),
                pos=tuple(_c(v) for v in m.jnt_pos[j]), q0=_c(m.qpos0[m.jnt_qposadr[j]])))
        self.dof_body = [int(b) for b in m.dof_bodyid]
        self.dof_parent = [int(p) for p in m.dof_parentid]
        self.site_body = [int(b) for b in m.site_bodyid]
        self.site_pos = [tuple(_c(v) for v in p) for p in m.site_pos]
        grav = np.zeros(3) if (m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_GRAVITY) \
            else m.opt.gravity
        self.gravity = tuple(_c(v) for v in grav)
        sub_m = np.zeros(m.nbody)
        for b in range(m.nbody - 1, -1, -1):
            sub_m[b] += m.body_mass[b]
            if b > 0:
                sub_m[self.parent[b]] += sub_m[b]
        self.subtree_mass = [float(v) for v in sub_m]

        self.depth = [0] * m.nbody
        for b in range(1, m.nbody):
            self.depth[b] = self.depth[self.parent[b]] + 1
        self.levels = [[b for b in range(1, m.nbody) if self.depth[b] == lv]
                       for lv in range(1, max(self.depth) + 1)]
        h = [0] * m.nv
        for i in range(m.nv - 1, -1, -1):
            p = self.dof_parent[i]
            if p >= 0:
                h[p] = max(h[p], h[i] + 1)
        self.dof_by_height = [[i for i in range(m.nv) if h[i] == k] for k in range(max(h) + 1)]
        dd = [len(self.ancestors(i)) - 1 for i in range(m.nv)]
        self.dof_by_depth = [[i for i in range(m.nv) if dd[i] == k] for k in range(max(dd) + 1)]

    def ancestors(self, i: int) -> list[int]:
        """Dofs on the path from dof i to the root, i first."""
        out = []
        while i >= 0:
            out.append(i)
            i = self.dof_parent[i]
        return out


# ---------------------------------------------------------------------------
# forward dynamics quantities
# ---------------------------------------------------------------------------
class Kin:
    """Scalar results of :func:`forward` (nested tuples of scalars), and
    :meth:`arrays` for the MJX Data fields they stand for."""

    def __init__(self, **kw):
        self.__dict__.update(kw)


def _stack(x, dtype):
    if isinstance(x, tuple):
        return stack([_stack(v, dtype) for v in x])
    return jnp.asarray(x, dtype)


def stack(xs: list, axis: int = 0) -> Array:
    """``jnp.stack(xs, axis)`` built from concatenates of at most 8 operands,
    which XLA:CPU fuses with their producers (a wider one it does not)."""
    if len(xs) <= 8:
        return jnp.stack(xs, axis)
    parts = [jnp.stack(xs[i:i + 8], axis) for i in range(0, len(xs), 8)]
    while len(parts) > 8:
        parts = [jnp.concatenate(parts[i:i + 8], axis) for i in range(0, len(parts), 8)]
    return jnp.concatenate(parts, axis)


def forward(tree: Tree, qpos: Array, qvel: Array) -> Kin:
    """Kinematics, COM, cdof, cvel, mass matrix and bias force of one state.

    Args:
      tree: static model tables. qpos (nq,), qvel (nv,): one walker's state.
    """
    t = tree
    q = [qpos[i] for i in range(t.nq)]
    qd = [qvel[i] for i in range(t.nv)]
    nb = t.nbody
    xpos, xmat, xipos, ximat = [_Z3] * nb, [_I3] * nb, [_Z3] * nb, [_I3] * nb
    anchor, axis = [None] * t.nv, [None] * t.nv  # world anchor / hinge axis per dof
    dof_free = [None] * t.nv  # ("lin", k) / ("rot", k) for free-joint dofs
    # stage 0: every transcendental of the kinematics (XLA gives each shared
    # expensive scalar a kernel of its own unless they are stacked together)
    trig = {}
    for b in range(1, nb):
        for jn in t.joints[b]:
            a = jn["qadr"]
            if jn["free"]:
                qw, qx, qy, qz = q[a + 3], q[a + 4], q[a + 5], q[a + 6]
                n = jnp.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
                trig[a] = 1.0 / jnp.where(n > 0, n, 1.0)
            else:
                ang = sub(q[a], jn["q0"])
                trig[a] = (jnp.cos(ang), jnp.sin(ang))
    trig = materialize(trig, t.stages)
    for level in t.levels:  # one stage per tree level
        for b in level:
            p = t.parent[b]
            pos = vadd(xpos[p], matvec(xmat[p], t.body_pos[b]))
            R = matmul(xmat[p], t.body_R[b])
            for jn in t.joints[b]:
                a = jn["qadr"]
                if jn["free"]:
                    pos = (q[a], q[a + 1], q[a + 2])
                    qw, qx, qy, qz = q[a + 3], q[a + 4], q[a + 5], q[a + 6]
                    inv = trig[a]
                    R = quat_to_mat((qw * inv, qx * inv, qy * inv, qz * inv))
                    for k in range(6):
                        anchor[jn["dadr"] + k] = pos
                        dof_free[jn["dadr"] + k] = ("lin", k) if k < 3 else ("rot", k - 3)
                        axis[jn["dadr"] + k] = R  # rotation axes = columns of xmat
                else:
                    anc = vadd(pos, matvec(R, jn["pos"]))
                    ax = matvec(R, jn["axis"])
                    R = matmul(R, axis_angle_mat(jn["axis"], *trig[a]))
                    pos = vsub(anc, matvec(R, jn["pos"]))
                    anchor[jn["dadr"]], axis[jn["dadr"]] = anc, ax
            xpos[b], xmat[b] = pos, R
        xpos, xmat, anchor, axis = materialize((xpos, xmat, anchor, axis), t.stages)
    for b in range(1, nb):
        xipos[b] = vadd(xpos[b], matvec(xmat[b], t.ipos[b]))
        ximat[b] = matmul(xmat[b], t.iR[b])
    site_xpos = [vadd(xpos[t.site_body[s]], matvec(xmat[t.site_body[s]], t.site_pos[s]))
                 for s in range(t.nsite)]

    # subtree centres of mass
    acc = [vscale(t.mass[b], xipos[b]) for b in range(nb)]
    for b in range(nb - 1, 0, -1):
        acc[t.parent[b]] = vadd(acc[t.parent[b]], acc[b])
    subtree_com = [vscale(1.0 / t.subtree_mass[b], acc[b]) if t.subtree_mass[b] > 0
                   else xipos[b] for b in range(nb)]
    xipos, ximat, site_xpos, subtree_com = materialize(
        (xipos, ximat, site_xpos, subtree_com), t.stages)

    # motion subspaces at the root's subtree COM
    cdof = []
    for i in range(t.nv):
        c = subtree_com[t.rootid[t.dof_body[i]]]
        off = vsub(c, anchor[i])
        if dof_free[i] is not None and dof_free[i][0] == "lin":
            e = tuple(1.0 if k == dof_free[i][1] else 0.0 for k in range(3))
            cdof.append((_Z3, e))
        else:
            ax = col(axis[i], dof_free[i][1]) if dof_free[i] is not None else axis[i]
            cdof.append((ax, cross(ax, off)))
    cdof = materialize(cdof, t.stages)

    # body velocities, velocity-product accelerations (MuJoCo's cdof_dot order)
    zero6 = (_Z3, _Z3)
    cvel = [zero6] * nb
    cacc = [zero6] * nb
    cacc[0] = (_Z3, vscale(-1.0, t.gravity))
    for level in t.levels:
        for b in level:
            v = cvel[t.parent[b]]
            a = cacc[t.parent[b]]
            dofs = [i for i in range(t.nv) if t.dof_body[i] == b]
            k = 0
            while k < len(dofs):
                i = dofs[k]
                if dof_free[i] is not None:  # free joint: 3 translations, 3 rotations
                    for j in dofs[k:k + 3]:
                        v = sadd(v, sscale(qd[j], cdof[j]))
                    rot = dofs[k + 3:k + 6]
                    for j in rot:
                        a = sadd(a, sscale(qd[j], cross_motion(v, cdof[j])))
                    for j in rot:
                        v = sadd(v, sscale(qd[j], cdof[j]))
                    k += 6
                else:
                    a = sadd(a, sscale(qd[i], cross_motion(v, cdof[i])))
                    v = sadd(v, sscale(qd[i], cdof[i]))
                    k += 1
            cvel[b], cacc[b] = v, a
        cvel, cacc = materialize((cvel, cacc), t.stages)

    # spatial inertias at the root's subtree COM, and each body's own RNE force
    cinert = [None] * nb
    cfrc = [None] * nb
    for b in range(1, nb):
        r = vsub(xipos[b], subtree_com[t.rootid[b]])
        m = t.mass[b]
        Rm = ximat[b]
        Ii = t.inertia[b]
        Iw = tuple(tuple(sum_(*(mul(mul(Rm[i][k], Ii[k]), Rm[j][k]) for k in range(3)))
                         for j in range(3)) for i in range(3))
        rr = dot(r, r)
        Ic = tuple(tuple(add(Iw[i][j], mul(m, sub(rr if i == j else 0.0, mul(r[i], r[j]))))
                         for j in range(3)) for i in range(3))
        cinert[b] = (Ic, vscale(m, r), m)
    cinert = materialize(cinert, t.stages)
    for b in range(1, nb):
        f = inert_mul(cinert[b], cacc[b])
        cfrc[b] = sadd(f, cross_force(cvel[b], inert_mul(cinert[b], cvel[b])))
    cfrc = materialize(cfrc, t.stages)

    # bias force (RNE) and composite inertias (CRB), leaves to root, a level a stage
    crb = list(cinert)
    for level in t.levels[::-1]:
        for b in level:
            p = t.parent[b]
            if p > 0:
                cfrc[p] = sadd(cfrc[p], cfrc[b])
                crb[p] = inert_add(crb[p], crb[b])
        cfrc, crb = materialize((cfrc, crb), t.stages)
    qfrc_bias = [sdot(cdof[i], cfrc[t.dof_body[i]]) for i in range(t.nv)]

    f = materialize([inert_mul(crb[t.dof_body[i]], cdof[i]) for i in range(t.nv)], t.stages)
    M = {(i, j): sdot(cdof[j], f[i]) for i in range(t.nv) for j in t.ancestors(i)}
    qfrc_bias, M = materialize((qfrc_bias, M), t.stages)

    return Kin(xpos=xpos, xmat=xmat, xipos=xipos, ximat=ximat, subtree_com=subtree_com,
               cdof=cdof, cvel=cvel, qfrc_bias=qfrc_bias, M=M, site_xpos=site_xpos)


def arrays(kin: Kin, dtype) -> dict:
    """The MJX Data fields that :func:`forward` computes, as arrays."""
    return dict(
        xpos=_stack(tuple(kin.xpos), dtype), xmat=_stack(tuple(kin.xmat), dtype),
        xipos=_stack(tuple(kin.xipos), dtype),
        subtree_com=_stack(tuple(kin.subtree_com), dtype),
        site_xpos=_stack(tuple(kin.site_xpos), dtype),
        cdof=_stack(tuple(a + b for a, b in kin.cdof), dtype),
        cvel=_stack(tuple(a + b for a, b in kin.cvel), dtype),
        qfrc_bias=_stack(tuple(kin.qfrc_bias), dtype))


def mass_matrix(tree: Tree, kin: Kin, dtype) -> Array:
    """Dense (nv, nv) joint-space inertia (for checks)."""
    rows = [[0.0] * tree.nv for _ in range(tree.nv)]
    for (i, j), v in kin.M.items():
        rows[i][j] = rows[j][i] = v
    return _stack(tuple(tuple(r) for r in rows), dtype)


def solve(tree: Tree, A: dict, b: list) -> list:
    """x = A^-1 b for a symmetric positive-definite A with the tree's sparsity
    (entries (i, j) for j an ancestor of i, i.e. ``kin.M``'s keys), by MuJoCo's
    reverse-order L^T D L factorisation (no fill-in). Dofs of the same height
    in the tree (e.g. the two ankles) are eliminated in one stage."""
    t = tree
    L = materialize(dict(A), t.stages)
    inv = [None] * t.nv
    for group in t.dof_by_height:  # leaves first: row k is final once its
        for k, v in zip(group, materialize([1.0 / L[(k, k)] for k in group], t.stages)):
            inv[k] = v             # descendants are eliminated
        for k in group:
            for i in t.ancestors(k)[1:]:
                tmp = mul(L[(k, i)], inv[k])
                for j in t.ancestors(i):
                    L[(i, j)] = sub(L[(i, j)], mul(tmp, L[(k, j)]))
                L[(k, i)] = tmp
        L = materialize(L, t.stages)
    x = list(b)
    for group in t.dof_by_height:  # x <- L^-T x
        for i in group:
            for j in t.ancestors(i)[1:]:
                x[j] = sub(x[j], mul(L[(i, j)], x[i]))
        x = materialize(x, t.stages)
    x = [mul(x[i], inv[i]) for i in range(t.nv)]
    for group in t.dof_by_depth:  # x <- L^-1 x (root first)
        for i in group:
            for j in t.ancestors(i)[1:]:
                x[i] = sub(x[i], mul(L[(i, j)], x[j]))
        x = materialize(x, t.stages)
    return x


def integrate(tree: Tree, qpos: Array, qvel: Array, qacc: list, dt: float
              ) -> tuple[Array, Array]:
    """MuJoCo's semi-implicit Euler: qvel += dt qacc, then positions with the new
    qvel (free-joint quaternions rotated in the body frame and normalised)."""
    t = tree
    dtype = qpos.dtype
    v = [add(qvel[i], mul(dt, qacc[i])) for i in range(t.nv)]
    q = [qpos[i] for i in range(t.nq)]
    for jn in (jn for body in t.joints for jn in body):
        a, d = jn["qadr"], jn["dadr"]
        if not jn["free"]:
            q[a] = q[a] + dt * v[d]
            continue
        for k in range(3):
            q[a + k] = q[a + k] + dt * v[d + k]
        wx, wy, wz = v[d + 3], v[d + 4], v[d + 5]
        n = jnp.sqrt(wx * wx + wy * wy + wz * wz)
        inv = 1.0 / (n + 1e-6 * (n == 0.0))
        half = 0.5 * dt * n
        s, c = jnp.sin(half) * inv, jnp.cos(half)
        rx, ry, rz = wx * s, wy * s, wz * s
        w0, x0, y0, z0 = q[a + 3], q[a + 4], q[a + 5], q[a + 6]
        qw = w0 * c - x0 * rx - y0 * ry - z0 * rz
        qx = w0 * rx + x0 * c + y0 * rz - z0 * ry
        qy = w0 * ry - x0 * rz + y0 * c + z0 * rx
        qz = w0 * rz + x0 * ry - y0 * rx + z0 * c
        nq = jnp.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        ninv = 1.0 / (nq + 1e-6 * (nq == 0.0))
        q[a + 3], q[a + 4], q[a + 5], q[a + 6] = qw * ninv, qx * ninv, qy * ninv, qz * ninv
    return (stack([jnp.asarray(x, dtype) for x in q]), stack([jnp.asarray(x, dtype) for x in v]))
