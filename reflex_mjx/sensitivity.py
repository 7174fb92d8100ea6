"""Sensitivity of gait outcomes to control and physical parameters (issue 5).

The outcomes of a short horizon (1-3 strides) that starts from a state reached
by a warm-up rollout are differentiated with respect to a flat parameter vector

    x = [pvec (48,) | body masses (7,) | F_max (9,) | l_opt (9,) | l_slack (9,) | k_z]

(muscle constants are shared by both legs). Changing a body mass scales its
inertia by the same factor and updates the subtree masses; the dynamics (mass
matrix, gravity, COM) follow, while the controller's internal constants stay
nominal (the body weight normalising the lateral leg load and the mass weights
of the COM-velocity sensor live in the static ``ModelSpec``).

Outcomes (smooth per-step accumulators over the horizon of n steps; COM from
``data.subtree_com`` with the traced masses):

* ``speed``: mean forward speed (x_COM(n) - x_COM(0)) / (n dt) [m/s]
* ``cot``: cost of transport E_M / (m |d|) with E_M the metabolic energy of the
  horizon, m the total mass, d the horizontal COM displacement [J/(kg m)]
* ``peak_grf``: soft maximum tau log sum_k,foot exp(F_z/tau) of the vertical
  GRF of either foot, tau = ``peak_temp`` [N]
* ``lat_excursion``: soft max - soft min of the lateral COM position [m]
* ``cost``: the steady branch of SG2013 eq. (6),
  c_1 |v_avg - v_target| + c_2 C_E, over the horizon [1]

The warm-up state is a constant of the derivative (the sensitivity of the
horizon, not of the warm-up), so the initial-condition parameters have zero
derivatives unless the warm-up is 0, where the horizon starts from
``sim.init_state`` inside the differentiated function.

Over a stride the exact derivative is not just uninformative but explodes
(float32 overflows, float64 reaches elasticities of 1e90): two explicitly
integrated stiff pieces chatter in the forward run, bounded only by
saturation, while their linearization grows by 10-50x per step:

* the CE length of a muscle at minimal activation (swing-leg GAS in the
  eccentric f_v branch, dt dv_ce/dl_ce ~ -50; swing HFL jumping between the
  v clips), and
* a slowly sliding contact point (friction gain mu F_n / |v_t| at 1-3 cm/s).

:func:`variant` maps one width w [m/s] to a stabilized, smooth model:
:func:`smooth_config` (sliding direction regularized over w, softplus
rectifications, sigmoid stance switch) plus a backward-Euler CE-length
update (:func:`step`). w = 0 is the exact simulator; w = 0.1 m/s (the CLI
default) keeps the adjoint bounded over a stride and the Jacobian consistent
with float64 finite differences (``reflex-mjx sensitivity --fd-check``).

Entry point for the CLI: :func:`run` (jits, writes the CSV, plot and the
finite-difference check). Everything else is a pure function.

References:
  [SG2013] Song & Geyer 2013, eq. (6). [GH2010] Geyer & Herr 2010.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from reflex_mjx import constants, muscle, sim
from reflex_mjx.types import Array, static_field, struct

OUTCOMES = ("speed", "cot", "peak_grf", "lat_excursion", "cost")
OUTCOME_UNITS = {"speed": "m/s", "cot": "J/(kg m)", "peak_grf": "N",
                 "lat_excursion": "m", "cost": "1"}
DEFAULT_STRIDE_S = 1.1  # stride time used when none can be measured [s]
STRIDE_CONTACT_N = 10.0  # foot load that counts as contact for the stride time [N]
PHYS_FIELDS = ("f_max", "l_opt", "l_slack")
STANCE_WIDTH_PER_UNIT = 100.0  # stance-switch width [N] per smoothing width [m/s]
RECT_WIDTH_PER_UNIT = 0.1  # rectification width per smoothing width
STANCE_THRESHOLD_WIDTHS = 4.0  # smoothed stance threshold, in stance widths


@struct
class OutcomeOptions:
    """Static choices of the smooth outcome accumulators.

    Attributes:
      peak_temp: temperature of the soft maximum of F_z [N].
      lat_temp: temperature of the soft max/min of the lateral COM [m].
      min_distance: lower bound of the distance in the CoT [m].
      drop_frac, drop_width: the trunk-drop measure (aux ``trunk_drop``) is the
        mean over steps of w softplus((drop_frac h0 - h)/w), h the trunk COM
        height, h0 its initial height [1], [m].
      implicit_muscle: integrate l_ce with backward Euler (see :func:`step`);
        False = the simulator's explicit Euler.
    """

    peak_temp: float = static_field(default=5.0)
    lat_temp: float = static_field(default=5e-4)
    min_distance: float = static_field(default=1e-3)
    drop_frac: float = static_field(default=0.85)
    drop_width: float = static_field(default=0.01)
    implicit_muscle: bool = static_field(default=False)


def step(env: sim.Env, pvec: Array, phys: sim.PhysParams, s: sim.SimState,
         implicit_muscle: bool = False) -> tuple[sim.SimState, sim.StepOutput]:
    """``sim.step``, optionally with a backward-Euler CE-length update.

    The explicit Euler l_ce <- l_ce + dt v_ce(l_ce) of the simulator is stable
    in the forward run only through saturation: at minimal activation the
    force balance makes dt dv_ce/dl_ce reach -50 or more (swing-leg GAS in the
    eccentric f_v branch, HFL between the v clips), the CE length chatters
    from one v clip to the other, and the linearization, hence every exact
    derivative through it, grows by 10-50x per step. With ``implicit_muscle``
    the update is backward Euler (:func:`reflex_mjx.muscle.ce_backward_euler`), unconditionally
    stable for the stiff direction. It replaces all ``muscle_substeps``;
    forces, energy and the activation update of this step are unchanged.
    """
    s2, out = sim.step(env, pvec, phys, s)
    if not implicit_muscle:
        return s2, out
    mp = phys.muscle
    l_mtu = sim.mtu_lengths(s.data, mp)
    l_ce = muscle.ce_backward_euler(s.muscle.act, s.muscle.l_ce, l_mtu, mp, env.cfg.muscle,
                              env.cfg.dt)
    l_ce = jnp.where(s2.alive > 0.5, l_ce, s2.muscle.l_ce)
    return s2.replace(muscle=s2.muscle.replace(l_ce=l_ce)), out


# ---------------------------------------------------------------------------
# parameter vector
# ---------------------------------------------------------------------------
def param_layout(env: sim.Env) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Names and groups of the entries of the flat parameter vector x.

    Groups: the table groups (sagittal, lateral, initial) for pvec, then
    ``mass``, ``F_max``, ``l_opt``, ``l_slack``, ``contact``.
    """
    names = list(env.table.names)
    groups = [s.group for s in env.table.specs]
    for b in constants.BODIES:
        names.append(f"mass_{b}")
        groups.append("mass")
    for field, group in zip(PHYS_FIELDS, ("F_max", "l_opt", "l_slack"), strict=True):
        for m in constants.MUSCLES:
            names.append(f"{group}_{m}")
            groups.append(group)
    names.append("k_z")
    groups.append("contact")
    return tuple(names), tuple(groups)


def pack(env: sim.Env, pvec: Array, phys: sim.PhysParams) -> Array:
    """Flat (n,) parameter vector x from pvec, the model masses and ``phys``."""
    dtype = jnp.result_type(float)
    return jnp.concatenate([
        jnp.asarray(pvec, dtype),
        jnp.asarray(env.mx.body_mass[1:], dtype),
        *(jnp.asarray(getattr(phys.muscle, f), dtype) for f in PHYS_FIELDS),
        jnp.asarray(phys.contact.k_z, dtype)[None],
    ])


def _subtree_matrix(mx) -> np.ndarray:
    """(nbody, nbody) S with S[b, c] = 1 if body c lies in the subtree of b."""
    parent = np.asarray(mx.body_parentid)
    nb = len(parent)
    s = np.eye(nb)
    for c in range(1, nb):
        b = parent[c]
        while True:
            s[b, c] = 1.0
            if b == 0:
                break
            b = parent[b]
    return s


def traced_model_config(cfg: sim.SimConfig) -> sim.SimConfig:
    """``cfg`` with a rigid-body pipeline that reads the masses from ``env.mx``,
    where :func:`unpack` puts the traced ones. The fused pipeline computes with
    the model's numbers fixed at ``make_env``, so it becomes the lean one (the
    same dynamics to float rounding, tests/test_sim.py)."""
    return sim.with_options(cfg, pipeline="lean") if cfg.pipeline == "fused" else cfg


def unpack(env: sim.Env, x: Array, phys: sim.PhysParams
           ) -> tuple[sim.Env, Array, sim.PhysParams]:
    """(env with updated masses/inertias, pvec, phys) from a flat vector x.

    Args:
      env: environment whose model holds the reference masses; its pipeline
        must read them from the model ("lean" or "mjx", see
        :func:`traced_model_config`).
      x: (n,) flat parameters (see :func:`param_layout`).
      phys: physical parameters whose other fields are kept.
    """
    if env.cfg.pipeline == "fused":
        raise ValueError("the fused pipeline keeps the model's masses fixed, so their "
                         "derivatives would be missing; build the env from "
                         "traced_model_config(cfg) (pipeline 'lean' or 'mjx')")
    n_p = len(env.table)
    nb = len(constants.BODIES)
    nm = constants.N_MUSCLES_PER_LEG
    pvec = x[:n_p]
    mass = x[n_p:n_p + nb]
    o = n_p + nb
    fields = {f: x[o + k * nm:o + (k + 1) * nm] for k, f in enumerate(PHYS_FIELDS)}
    k_z = x[o + len(PHYS_FIELDS) * nm]
    mx = env.mx
    m0 = jnp.asarray(mx.body_mass)
    bm = jnp.concatenate([m0[:1].astype(x.dtype), mass])
    ratio = jnp.where(m0 > 0, bm / jnp.where(m0 > 0, m0, 1.0), 1.0)
    mx = mx.replace(
        body_mass=bm,
        body_inertia=jnp.asarray(mx.body_inertia) * ratio[:, None],
        body_subtreemass=jnp.asarray(_subtree_matrix(mx), x.dtype) @ bm,
    )
    phys = phys.replace(muscle=phys.muscle.replace(**fields),
                        contact=phys.contact.replace(k_z=k_z))
    return env.replace(mx=mx), pvec, phys


def param_scale(env: sim.Env, x0: np.ndarray) -> np.ndarray:
    """Typical magnitude of each parameter: |x0|, or 1% of the bound range of a
    control parameter whose value is (near) zero."""
    x0 = np.asarray(x0, np.float64)
    scale = np.abs(x0).copy()
    n_p = len(env.table)
    rng = env.table.hi - env.table.lo
    scale[:n_p] = np.maximum(scale[:n_p], 1e-2 * rng)
    return np.where(scale > 0, scale, 1.0)


def smooth_config(cfg: sim.SimConfig, width: float) -> sim.SimConfig:
    """Smooth variant of ``cfg`` for one width w [m/s] (0 = exact law).

    contact.smooth_width = w (sliding direction v/sqrt(|v|^2 + w^2); depth
    softplus over w * 1e-2 m), reflex.rect_width = 0.1 w (softplus of the
    reflex rectifications), reflex.stance_width = 100 w [N] with the stance
    threshold raised by 4 stance widths (an unloaded leg then reads ~0.02
    stance, not 0.5). The sliding width sets the largest explicit friction
    gain mu F_n / w: w ~ 0.1 m/s keeps dt times it below the stability limit
    of a foot point, smaller widths leave the friction chatter of the exact law.
    """
    if not (math.isfinite(width) and width >= 0):
        raise ValueError(f"width must be >= 0 and finite, got {width}")
    if width == 0:
        return cfg
    w_n = STANCE_WIDTH_PER_UNIT * width
    return sim.with_options(cfg, **{
        "reflex.rect_width": float(RECT_WIDTH_PER_UNIT * width),
        "reflex.stance_width": float(w_n),
        "reflex.stance_threshold": float(cfg.reflex.stance_threshold
                                         + STANCE_THRESHOLD_WIDTHS * w_n),
        "contact.smooth_width": float(width),
    })


# ---------------------------------------------------------------------------
# outcomes of a horizon
# ---------------------------------------------------------------------------
@struct
class _Acc:
    energy: Array
    lse_fz: Array  # (2,)
    lse_ymax: Array
    lse_ymin: Array
    drop: Array


def _com(env: sim.Env, d) -> Array:
    """Whole-body COM (3,) of the current qpos with the model's (traced) masses."""
    from mujoco import mjx

    d = mjx.kinematics(env.mx, d)
    m = env.mx.body_mass
    return jnp.sum(m[:, None] * d.xipos, axis=0) / jnp.sum(m)


def _scan_steps(body, carry, n_steps: int, block: int):
    """n_steps of ``body`` with lax.scan; block > 0 nests the scan in
    jax.checkpoint'ed blocks of ``block`` steps (memory ~ n/block + block)."""
    if block <= 0 or block >= n_steps:
        return jax.lax.scan(body, carry, None, length=n_steps)[0]
    n_blocks, rest = divmod(n_steps, block)

    @jax.checkpoint
    def run_block(c):
        return jax.lax.scan(body, c, None, length=block)[0]

    carry = jax.lax.scan(lambda c, _: (run_block(c), None), carry, None,
                         length=n_blocks)[0]
    if rest:
        carry = jax.lax.scan(body, carry, None, length=rest)[0]
    return carry


def auto_block(n_steps: int) -> int:
    """Checkpoint block of about sqrt(n_steps) steps."""
    return max(1, int(round(math.sqrt(n_steps))))


def horizon_outcomes(env: sim.Env, x: Array, phys: sim.PhysParams, s0: sim.SimState | None,
                     n_steps: int, block: int = 0, opts: OutcomeOptions = OutcomeOptions()
                     ) -> tuple[Array, dict]:
    """Outcomes (5,) of an n-step horizon as a smooth function of x.

    Args:
      env: static environment (reference masses). x: (n,) flat parameters.
      phys: physical parameters (other fields). s0: start state (a constant),
        or None to start from ``sim.init_state`` with these parameters.
      n_steps: horizon length (static). block: checkpoint block (0 = none).
      opts: accumulator options.

    Returns:
      (y in OUTCOMES order, aux dict: alive, energy_J, distance_m, mass_kg,
      trunk_drop [m] (differentiable, see OutcomeOptions)).
    """
    env_t, pvec, phys_t = unpack(env, x, phys)
    if s0 is None:
        s0 = sim.init_state(env_t, pvec, phys_t)
    dtype = x.dtype
    trunk = env.spec.trunk_body
    dt = env.cfg.dt
    y_ref = jax.lax.stop_gradient(s0.data.subtree_com[trunk, 1])
    com0 = _com(env_t, s0.data)
    neg = jnp.asarray(-1e9, dtype)
    acc0 = _Acc(energy=jnp.zeros((), dtype), lse_fz=jnp.full((2,), neg),
                lse_ymax=neg, lse_ymin=neg, drop=jnp.zeros((), dtype))
    h_drop = opts.drop_frac * s0.h0

    def body(carry, _):
        s, acc = carry
        s2, out = step(env_t, pvec, phys_t, s, opts.implicit_muscle)
        y = (s2.data.subtree_com[trunk, 1] - y_ref) / opts.lat_temp  # COM of step start
        acc = _Acc(
            energy=acc.energy + dt * out.power * s2.alive,
            lse_fz=jnp.logaddexp(acc.lse_fz, out.grf[:, 2] / opts.peak_temp),
            lse_ymax=jnp.logaddexp(acc.lse_ymax, y),
            lse_ymin=jnp.logaddexp(acc.lse_ymin, -y),
            drop=acc.drop + opts.drop_width * jnp.logaddexp(
                0.0, (h_drop - s2.data.xipos[trunk, 2]) / opts.drop_width),
        )
        return (s2, acc), None

    s, acc = _scan_steps(body, (s0, acc0), n_steps, block)
    com1 = _com(env_t, s.data)
    t = n_steps * dt
    disp = com1 - com0
    mass = jnp.sum(env_t.mx.body_mass)
    dist = jnp.sqrt(disp[0] ** 2 + disp[1] ** 2 + 1e-12)
    speed = disp[0] / t
    cot = acc.energy / (mass * jnp.maximum(dist, opts.min_distance))
    peak = opts.peak_temp * jnp.logaddexp(acc.lse_fz[0], acc.lse_fz[1])
    lat = opts.lat_temp * (acc.lse_ymax + acc.lse_ymin)
    cc = env.cfg.cost
    v_avg = disp[:2] / t
    dv2 = jnp.sum((v_avg - jnp.asarray(cc.v_target, dtype)) ** 2)
    cost = cc.c1 * jnp.sqrt(dv2 + 1e-12) + cc.c2 * cot
    y = jnp.stack([speed, cot, peak, lat, cost])
    aux = {"alive": s.alive, "energy_J": acc.energy, "distance_m": dist, "mass_kg": mass,
           "trunk_drop": acc.drop / n_steps}
    return y, aux


def jacobian(env: sim.Env, x: Array, phys: sim.PhysParams, s0, n_steps: int,
             mode: str = "rev", block: int = 0, opts: OutcomeOptions = OutcomeOptions()
             ) -> tuple[Array, Array, dict]:
    """Jacobian (5, n) of :func:`horizon_outcomes` w.r.t. x.

    Args:
      mode: "rev" (jax.jacrev: one forward pass + 5 vmapped VJPs; use
        ``block`` to bound memory) or "fwd" (jax.jacfwd: n vmapped JVPs, no
        residual memory).

    Returns:
      (J, y, aux).
    """
    def f(x):
        y, aux = horizon_outcomes(env, x, phys, s0, n_steps, block, opts)
        return y, (y, aux)

    if mode == "rev":
        jac, (y, aux) = jax.jacrev(f, has_aux=True)(x)
    elif mode == "fwd":
        jac, (y, aux) = jax.jacfwd(f, has_aux=True)(x)
    else:
        raise ValueError(f"unknown mode {mode!r} (use 'rev' or 'fwd')")
    return jac, y, aux


def fd_points(x0: np.ndarray, h: np.ndarray) -> np.ndarray:
    """(2n, n) points x0 + h_i e_i (first n rows) and x0 - h_i e_i."""
    n = len(x0)
    e = np.diag(h)
    return np.concatenate([x0[None] + e, x0[None] - e]).reshape(2 * n, n)


def fd_jacobian(y_pts: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Central differences (m, n) from outcomes (2n, m) at :func:`fd_points`."""
    n = len(h)
    return ((y_pts[:n] - y_pts[n:]) / (2.0 * h[:, None])).T


def normalized(jac: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """d ln(y)/d ln(x) = (dy/dx) x / y, shape (m, n); NaN where y == 0."""
    y = np.asarray(y, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(y[:, None] != 0, jac * np.asarray(x)[None, :] / y[:, None], np.nan)


def kinks(y0: np.ndarray, y_pts: np.ndarray, h: np.ndarray, scale: np.ndarray,
          tol: float = 1e-2) -> np.ndarray:
    """(m, n) mask of parameters at which an outcome is not differentiable:
    the one-sided differences disagree by more than ``tol`` of the larger
    one (smooth functions differ by O(h y''); a kink, e.g. a prestimulation
    sitting on the 0.01 stimulation clip, by O(y'))."""
    n = len(h)
    d_plus = ((y_pts[:n] - y0[None]) / h[:, None]).T * scale[None]
    d_minus = ((y0[None] - y_pts[n:]) / h[:, None]).T * scale[None]
    big = np.maximum(np.abs(d_plus), np.abs(d_minus))
    ref = 1e-3 * np.max(big, axis=1, keepdims=True) + 1e-300
    return np.abs(d_plus - d_minus) > tol * np.maximum(big, ref)


def compare(ad: np.ndarray, fd: np.ndarray, scale: np.ndarray, y: np.ndarray,
            names: tuple[str, ...], kink: np.ndarray | None = None,
            floor: float = 1e-3) -> dict:
    """Relative error of autodiff vs finite differences per outcome.

    Both are scaled to elasticities e = J scale / |y|; the error of parameter
    i is |e_ad - e_fd| / max(|e_fd|, floor * max_j |e_fd,j|). Statistics are
    over the parameters whose |e_fd| or |e_ad| exceeds that floor (the others
    are < floor of the largest sensitivity in both) and, if ``kink`` (m, n) is
    given, that are not at a kink of the outcome (reported separately: no
    derivative exists there, so AD and FD legitimately differ).
    """
    out = {}
    kink = np.zeros(ad.shape, bool) if kink is None else kink
    for j, name in enumerate(OUTCOMES):
        s = scale / max(abs(float(y[j])), 1e-30)
        ea, ef = ad[j] * s, fd[j] * s
        ref = floor * max(float(np.max(np.abs(ef))), 1e-30)
        with np.errstate(invalid="ignore"):
            rel = np.abs(ea - ef) / np.maximum(np.abs(ef), ref)
        rel = np.where(np.isfinite(rel), rel, np.inf)
        keep = (np.abs(ef) >= ref) | (np.abs(ea) >= ref) | ~np.isfinite(ea)
        smooth = keep & ~kink[j]
        r, r_all = rel[smooth], rel[keep]
        worst = int(np.argmax(np.where(smooth, rel, -1.0)))
        worst_all = int(np.argmax(np.where(keep, rel, -1.0)))
        k_idx = np.flatnonzero(keep & kink[j])
        out[name] = {
            "max_rel": float(np.max(r)) if r.size else 0.0,
            "median_rel": float(np.median(r)) if r.size else 0.0,
            "n_params": int(r.size),
            "worst_param": names[worst] if r.size else None,
            "max_rel_incl_kinks": float(np.max(r_all)) if r_all.size else 0.0,
            "median_rel_incl_kinks": float(np.median(r_all)) if r_all.size else 0.0,
            "p90_rel_incl_kinks": float(np.percentile(r_all, 90)) if r_all.size else 0.0,
            "n_params_incl_kinks": int(r_all.size),
            "worst_param_incl_kinks": names[worst_all] if r_all.size else None,
            "kink_params": {names[i]: float(rel[i]) for i in k_idx},
        }
    return out


# ---------------------------------------------------------------------------
# warm-up rollout with a per-step trace
# ---------------------------------------------------------------------------
_NM = 2 * constants.N_MUSCLES_PER_LEG
# column ranges of the mode signature (:func:`trace_steps`), in order
MODE_SLICES = {"stick": slice(0, 8), "stance": slice(8, 10), "double_support": slice(10, 12),
               "feet_loaded": slice(12, 14), "muscle_branch": slice(14, 14 + _NM),
               "stim_clip": slice(14 + _NM, 14 + 2 * _NM)}
N_MODE = MODE_SLICES["stim_clip"].stop  # columns of the mode signature
# bit k of a muscle's branch code (:func:`_muscle_modes`) is set when ...
MUSCLE_BRANCH_BITS = ("f_v_above_1", "f_v_beyond_n_ecc", "v_at_low_clip", "v_at_high_clip",
                      "tendon_taut", "pe_active", "be_active")


def mode_fields(mode: np.ndarray) -> dict[str, np.ndarray]:
    """The mode signature (..., N_MODE) split into its named columns (MODE_SLICES), and
    each branch bit of MUSCLE_BRANCH_BITS as its own (..., 18) 0/1 array; muscles in the
    order left/right x constants.MUSCLE_INDEX."""
    mode = np.asarray(mode)
    out = {k: mode[..., sl] for k, sl in MODE_SLICES.items()}
    code = out["muscle_branch"].astype(int)
    out.update({b: (code >> k) & 1 for k, b in enumerate(MUSCLE_BRANCH_BITS)})
    return out


def _muscle_modes(env: sim.Env, phys: sim.PhysParams, s: sim.SimState, stim: Array
                  ) -> Array:
    """(2, 9) integer-valued code of the piecewise branch of each muscle at the
    start of a step: f_v branch (concentric / eccentric / beyond N), v clip
    low / high, tendon taut, PE and BE active; and (2, 9) stimulation clip."""
    mp = phys.muscle
    l_mtu = sim.mtu_lengths(s.data, mp)
    mo = muscle.mtu_state_derivative(s.muscle.act, s.muscle.l_ce, l_mtu, mp, env.cfg.muscle)
    vn = mo.v_ce / (mp.v_max * mp.l_opt)
    lo, hi = env.cfg.muscle.v_norm_clip
    b = [(mo.f_v > 1.0), (mo.f_v > muscle.N_ECC), (vn <= lo), (vn >= hi), (mo.force > 0),
         (mo.l_ce_norm > 1.0), (mo.l_ce_norm < 1.0 - muscle.W)]  # MUSCLE_BRANCH_BITS
    code = sum(x.astype(vn.dtype) * 2.0**k for k, x in enumerate(b))
    clip = (stim <= 0.01).astype(vn.dtype) + 2.0 * (stim >= 1.0)
    return jnp.concatenate([code.reshape(-1), clip.reshape(-1)])


def trace_steps(env: sim.Env, pvec: Array, phys: sim.PhysParams, s: sim.SimState,
                n_steps: int, implicit_muscle: bool = False) -> tuple[sim.SimState, dict]:
    """``n_steps`` of :func:`step` (lax.scan) recording what the stride and
    window searches need.

    Returns:
      (state, trace) with trace fz (n, 2) vertical GRF [N]; mode (n, N_MODE)
      the hybrid-mode signature of each step: stick flags of the 8 points,
      delayed stance (2), DS flags (2), foot loaded (2), then per muscle the
      branch code and the stimulation clip of :func:`_muscle_modes`; alive (n,).
    """
    def body(s, _):
        s2, out = step(env, pvec, phys, s, implicit_muscle)
        fz = out.grf[:, 2]
        mode = jnp.concatenate([
            s2.contact.stick.reshape(-1), s2.reflex.stance_prev, s2.reflex.ds,
            (fz > 0).astype(fz.dtype), _muscle_modes(env, phys, s, out.stim)])
        return s2, {"fz": fz, "mode": mode, "alive": s2.alive}

    return jax.lax.scan(body, s, None, length=n_steps)


def stride_time(fz: np.ndarray, dt: float, min_swing: float = 0.1,
                threshold: float = 0.0) -> float | None:
    """Median time between successive heel strikes of the same foot [s]
    (:func:`reflex_mjx.gait.detect_events`, the one gait-event detector).

    Args:
      fz: (n, 2) vertical GRF per foot [N]; dt: step [s].
      min_swing: a touch-down counts after this much airborne time [s].

    Returns:
      The stride time, or None when no foot touched down twice.
    """
    from reflex_mjx import gait

    t = np.arange(fz.shape[0]) * dt
    strides = []
    for f in range(fz.shape[1]):
        # contact: fz above the threshold (the detector counts fz >= its level)
        hs, _ = gait.detect_events(t, fz[:, f], float(np.nextafter(threshold, np.inf)),
                                   min_swing, min_stance=0.0)
        strides += list(np.diff(hs))
    return float(np.median(strides)) if strides else None


def find_window(mode: np.ndarray, alive: np.ndarray, start: int, length: int,
                stride: int) -> int | None:
    """First index k >= start (k on a ``stride`` grid) such that the mode
    signature is constant over steps [k - 1, k + length] (no switch in the
    first step either) and the walker is alive."""
    n = len(mode)
    change = np.any(mode[1:] != mode[:-1], axis=1)  # change[k]: between k and k+1
    for k in range(start, n - length, stride):
        if not np.any(change[max(k - 1, 0):k + length]) and np.all(
                alive[k:k + length + 1] > 0.5):
            return k
    return None


# ---------------------------------------------------------------------------
# driver (entry point of the CLI; jits here)
# ---------------------------------------------------------------------------
def variant(cfg: sim.SimConfig, width: float, opts: OutcomeOptions = OutcomeOptions()
            ) -> tuple[sim.SimConfig, OutcomeOptions]:
    """Model variant of a smoothing width: (smooth_config(cfg, width), opts with
    the implicit CE update on for width > 0); width 0 = the simulator as is."""
    return smooth_config(cfg, width), opts.replace(implicit_muscle=width > 0)
