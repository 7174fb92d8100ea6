"""Compliant 3D foot-ground contact with stiction/sliding (SG2013 Sec. II-B).

Per foot two lumped contacts (heel, ball). The normal force of a lumped contact
is computed from the penetration of its centre and split equally between its
two virtual points (0.05 m apart at the heel, 0.10 m at the ball); each virtual
point carries its own tangential stiction/sliding state with half the
stiction stiffness. The different tangential forces of the two points produce
the ground reaction moment about the normal.

Normal (spec D.1):     F_n = k_z dz max(0, 1 - zdot/zdot_max),  dz >= 0
Sliding (D.2):         F_t = -mu_sl (F_n/2) v_t/|v_t|
Stiction (D.2, 3D):    F_t = -(k_x/2) dr max(0, 1 + e.v_t/xdot_max), e = dr/|dr|
slide -> stick when |v_t| < xdot_st (anchor := point); stick -> slide when
|F_stick| > mu_st F_n/2; no contact resets to slide.

The ground is a plane of arbitrary orientation (``Ground``): depth is measured
along its normal, so inclines and cross-slopes work in 3D (SG2013 Fig. 2c).
Depth >= 0 when penetrating (the opposite sign of MJX ``Contact.dist``).
A walker may instead carry its own terrain (:data:`TERRAIN_FIELDS`,
:func:`terrain_surface`): a plane with a ramp that starts at some distance and a
step up or down, as a height profile along the world x axis (the walking
direction), whose local normal and height each contact point uses.

Array shapes: lumped contacts (2, 2) = (foot l/r, heel/ball); virtual points
(2, 2, 2) = (foot, contact, inner/outer point).

References:
  [SG2013] Song & Geyer 2013, Sec. II-B. [GEYER-CODE] "Ground Friction Model".
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from reflex_mjx import vec
from reflex_mjx.types import Array, static_field, struct


@struct
class ContactParams:
    """Contact constants [SG2013].

    Attributes:
      k_z: normal stiffness of a lumped contact [N/m] (81.5 kN/m)
      zdot_max: normal relaxation speed [m/s] (0.03)
      k_x: stiction stiffness of a lumped contact [N/m] (8.2 kN/m; half per
        virtual point)
      xdot_max: stiction relaxation speed [m/s] (0.03)
      mu_st: stiction limit coefficient (0.9)
      mu_sl: sliding friction coefficient (0.8)
      v_stick: slide -> stick speed threshold [m/s] (0.01)
    """

    k_z: Array
    zdot_max: Array
    k_x: Array
    xdot_max: Array
    mu_st: Array
    mu_sl: Array
    v_stick: Array


@struct
class ContactOptions:
    """Static contact choices.

    Attributes:
      stick_clamp: clamp the stiction velocity factor at 0 ([UNRESOLVED] D.2,
        default True); False reproduces the unclamped Geyer-code law.
      smooth_width: 0 = exact hybrid law. > 0: sliding direction
        v_t / sqrt(|v_t|^2 + w^2) with w in m/s and depth softplus-smoothed over
        w * 1e-2 m (for gradient studies only).
      normal_factor_max: upper bound of the normal velocity factor
        1 - zdot/zdot_max (inf: the law of D.1, whose factor reaches about 11 at
        a 0.3 m/s touchdown; a bound limits the damping of the impact).
      normal_stiffness_scale: factor on the normal stiffness k_z of spec D.1,
        on its spring and its damping alike (1: the paper's 81.5 kN/m). Not in
        SG2013: a crude stand-in for the heel pad and the soft tissue that the
        rigid segments lack (the paper blames those for its exaggerated early
        stance forces). Below 1 the foot sinks deeper and the forefoot lands
        slower.
      legs: contact between the two legs (not in SG2013, whose legs pass through
        each other): "none" (the seed's model), "ankles" (the ankles are
        spheres that push each other apart, :func:`leg_force`) or "shanks"
        (the shanks, knee to ankle, are capsules that push each other apart at
        their closest points, :func:`shank_force`).
      leg_distance: centre distance at which the ankles (or the shank axes)
        touch [m] (0.08: about two malleolar half-widths, or two lower-shank
        radii, with soft tissue).
      leg_stiffness, leg_damping: the ankle contact's spring [N/m] and damper
        [N s/m] (2e4 and 200: 1 cm of overlap carries 200 N; damping ratio
        about 0.5 for the 2 kg of a foot and shank).
    """

    stick_clamp: bool = static_field(default=True)
    smooth_width: float = static_field(default=0.0)
    normal_factor_max: float = static_field(default=math.inf)
    normal_stiffness_scale: float = static_field(default=1.0)
    legs: str = static_field(default="none")
    leg_distance: float = static_field(default=0.08)
    leg_stiffness: float = static_field(default=2.0e4)
    leg_damping: float = static_field(default=200.0)


@struct
class Ground:
    """Ground plane.

    Attributes:
      normal: (3,) unit outward normal (world)
      origin: (3,) a point on the plane [m]
    """

    normal: Array
    origin: Array


@struct
class ContactState:
    """Friction state of the 8 virtual points.

    Attributes:
      stick: (2, 2, 2) 1.0 in stiction, 0.0 sliding/airborne
      anchor: (2, 2, 2, 3) stiction anchor points (world) [m]
    """

    stick: Array
    anchor: Array


@struct
class ContactOutput:
    """Contact forces.

    Attributes:
      force: (2, 2, 2, 3) force of the ground on each virtual point (world) [N]
      normal: (2, 2) normal force of each lumped contact [N]
      foot_force: (2, 3) total force on each foot (world) [N]
      foot_moment: (2,) moment about the ground normal through each foot's
        centre of pressure (free moment) [N m]
      damping: (2, 2) dF_n/d(zdot) magnitude of each lumped contact,
        k_z dz / zdot_max while the velocity factor is positive [N s/m]; the
        simulator integrates this part implicitly.
    """

    force: Array
    normal: Array
    foot_force: Array
    foot_moment: Array
    damping: Array


def default_params(dtype=jnp.float32) -> ContactParams:
    a = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    return ContactParams(
        k_z=a(81.5e3), zdot_max=a(0.03), k_x=a(8.2e3), xdot_max=a(0.03),
        mu_st=a(0.9), mu_sl=a(0.8), v_stick=a(0.01),
    )


def ground_from_slope(pitch: float = 0.0, roll: float = 0.0, dtype=jnp.float32) -> Ground:
    """Plane through the origin rising by ``pitch`` [rad] along +x and ``roll``
    [rad] along +y (z = x tan(pitch) + y tan(roll))."""
    n = jnp.array([-math.tan(pitch), -math.tan(roll), 1.0])
    n = n / jnp.linalg.norm(n)
    return Ground(normal=n.astype(dtype), origin=jnp.zeros(3, dtype))


def height(p: Array, ground: Ground) -> Array:
    """Signed height of points (..., 3) above the ground plane [m]."""
    return vec.dot(p - ground.origin, ground.normal)


# a walker's terrain row (SimState.terrain), by index: the plane's rise over run
# along +x and +y; a ramp whose extra rise over run along +x starts at x = ramp_x
# [m]; a step of height step_h [m] (+ up) at x = step_x [m] whose riser is a steep
# ramp of width step_w [m] (> 0)
TERRAIN_FIELDS = ("slope", "cross_slope", "ramp_x", "ramp_slope", "step_x", "step_h",
                  "step_w")
FAR = 1.0e6  # [m] where a ramp or step that a row does not have starts


def terrain_row(slope: float = 0.0, cross_slope: float = 0.0, ramp_x: float = FAR,
                ramp_slope: float = 0.0, step_x: float = FAR, step_h: float = 0.0,
                step_w: float = 0.01) -> tuple[float, ...]:
    """A terrain row (:data:`TERRAIN_FIELDS`); the defaults are level ground."""
    return (slope, cross_slope, ramp_x, ramp_slope, step_x, step_h, step_w)


def ground_z(x: Array, y: Array, row: Array) -> Array:
    """Ground height g(x, y) of the terrain ``row`` (:func:`terrain_surface`) [m]."""
    a, b, xr, sr, xs, hs, ws = (row[k] for k in range(len(TERRAIN_FIELDS)))
    return (a * x + b * y + sr * jnp.maximum(x - xr, 0.0)
            + hs * jnp.clip((x - xs) / ws, 0.0, 1.0))


def terrain_height(p: Array, row: Array) -> Array:
    """Clearance of points ``p`` (..., 3) above the terrain ``row`` [m]: the
    height over the ground below them measured as on the row's plane
    ((z - g) / sqrt(1 + slope^2 + cross_slope^2), :func:`height` on that plane),
    for the fall tests of segments far from the ground, which the local normal
    of a step's riser would tilt."""
    g = ground_z(p[..., 0], p[..., 1], row)
    return (p[..., 2] - g) / jnp.sqrt(1.0 + row[0] * row[0] + row[1] * row[1])


def terrain_profile(row, x0: float, x1: float, y: float = 0.0, n: int = 200):
    """The ground along the walking line for drawing: (xs, zs) numpy arrays [m]
    over [x0, x1] at y, with the ramp's and the step's corners among the xs, so
    that straight segments between them are the exact profile."""
    row = np.asarray(row, np.float64)
    corners = [row[2], row[4], row[4] + row[6]]
    xs = np.unique(np.concatenate([np.linspace(x0, x1, n),
                                   [c for c in corners if x0 < c < x1]]))
    return xs, np.asarray(ground_z(xs, np.full_like(xs, y), row), np.float64)


def terrain_surface(p: Array, row: Array) -> tuple[Array, Array]:
    """Height above the terrain and its outward unit normal under points ``p``
    (..., 3) [m], for the terrain ``row`` (:data:`TERRAIN_FIELDS`).

    The ground is z = g(x, y) = slope x + cross_slope y
    + ramp_slope max(0, x - ramp_x) + step_h clip((x - step_x) / step_w, 0, 1);
    the height is (z - g) n_z, the distance to the local tangent plane (exact on
    each plane piece), and the normal that of the piece under the point."""
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    a, b, xr, sr, xs, hs, ws = (row[k] for k in range(len(TERRAIN_FIELDS)))
    g = ground_z(x, y, row)
    gx = (a + jnp.where(x > xr, sr, 0.0)
          + jnp.where((x > xs) & (x < xs + ws), hs / ws, 0.0))
    gy = b + jnp.zeros_like(x)
    nz = 1.0 / jnp.sqrt(1.0 + gx * gx + gy * gy)
    return (z - g) * nz, jnp.stack([-gx * nz, -gy * nz, nz], axis=-1)


def safe_norm(x: Array, axis: int = -1) -> tuple[Array, Array]:
    """(|x|, x/|x|) with zero-safe values and gradients (MJX math.norm trick)."""
    sq = jnp.sum(x * x, axis=axis, keepdims=True)
    nz = sq > 0.0
    n = jnp.sqrt(jnp.where(nz, sq, 1.0))
    n = jnp.where(nz, n, 0.0)
    unit = x / jnp.where(nz, n, 1.0)
    return n[..., 0], unit


def leg_force(p_ankle: Array, v_ankle: Array, opts: ContactOptions) -> Array:
    """Force between the two ankles (spheres, ``opts.legs == "ankles"``).

    F = max(0, k pen + c dpen/dt) along the line between the ankle centres while
    pen = leg_distance - |p_l - p_r| > 0; equal and opposite on the two legs.

    Args:
      p_ankle, v_ankle: (2, 3) world positions and velocities of the left and
        right ankle joints [m, m/s].
      opts: contact options.

    Returns:
      (2, 3) force on each leg at its ankle [N] (zeros for ``legs="none"``).
    """
    if opts.legs == "none":
        return jnp.zeros_like(p_ankle)
    if opts.legs != "ankles":
        raise ValueError(f"unknown contact.legs option {opts.legs!r} (none, ankles, "
                         "shanks)")
    f = _pair_force(p_ankle[0] - p_ankle[1], v_ankle[0] - v_ankle[1], opts)
    return jnp.stack([f, -f])


def _pair_force(r: Array, v: Array, opts: ContactOptions) -> Array:
    """Spring-damper force on body a from body b, whose closest points are
    r = p_a - p_b apart and separate at v = v_a - v_b (zero without overlap)."""
    dist, unit = safe_norm(r)
    pen = opts.leg_distance - dist
    pen_rate = -jnp.sum(v * unit)
    mag = jnp.where(pen > 0.0,
                    jnp.maximum(opts.leg_stiffness * pen + opts.leg_damping * pen_rate, 0.0),
                    0.0)
    return mag * unit


def segment_closest(p0: Array, p1: Array, q0: Array, q1: Array) -> tuple[Array, Array]:
    """Parameters (s, t) in [0, 1] of the closest points p0 + s (p1 - p0) and
    q0 + t (q1 - q0) of two segments (branch-free; parallel segments take s = 0)."""
    u, w, r = p1 - p0, q1 - q0, p0 - q0
    a, e = jnp.sum(u * u), jnp.sum(w * w)
    b, c, f = jnp.sum(u * w), jnp.sum(u * r), jnp.sum(w * r)
    den = a * e - b * b
    ok = den > 1e-12 * a * e
    s = jnp.where(ok, jnp.clip((b * f - c * e) / jnp.where(ok, den, 1.0), 0.0, 1.0), 0.0)
    t_raw = (b * s + f) / e
    s = jnp.where(t_raw < 0.0, jnp.clip(-c / a, 0.0, 1.0),
                  jnp.where(t_raw > 1.0, jnp.clip((b - c) / a, 0.0, 1.0), s))
    t = jnp.clip((b * s + f) / e, 0.0, 1.0)
    return s, t


def shank_force(p_knee: Array, v_knee: Array, p_ankle: Array, v_ankle: Array,
                opts: ContactOptions) -> tuple[Array, Array]:
    """Contact between the two shanks (``opts.legs == "shanks"``): capsules on the
    knee-ankle segments that touch when their axes come within ``leg_distance``;
    the spring-damper of :func:`leg_force` acts at the closest points.

    Args:
      p_knee, v_knee, p_ankle, v_ankle: (2, 3) left/right knee and ankle joint
        positions and velocities [m, m/s] (world; both points move with the shank).

    Returns:
      (force (2, 3) on each shank [N], points (2, 3) where it acts [m]).
    """
    s, t = segment_closest(p_knee[0], p_ankle[0], p_knee[1], p_ankle[1])
    frac = jnp.stack([s, t])[:, None]
    pts = p_knee + frac * (p_ankle - p_knee)
    vel = v_knee + frac * (v_ankle - v_knee)  # rigid shank: velocity affine in position
    f = _pair_force(pts[0] - pts[1], vel[0] - vel[1], opts)
    return jnp.stack([f, -f]), pts


def init_state(p_virtual: Array) -> ContactState:
    """All points sliding, anchors at the current points."""
    return ContactState(stick=jnp.zeros(p_virtual.shape[:-1], p_virtual.dtype), anchor=p_virtual)


def forces(state: ContactState, p_center: Array, v_center: Array, p_virtual: Array,
           v_virtual: Array, cp: ContactParams, ground: Ground,
           opts: ContactOptions = ContactOptions(),
           surface: tuple[Array, Array] | None = None
           ) -> tuple[ContactState, ContactOutput]:
    """Contact forces and the updated stiction state.

    Args:
      state: friction state of the virtual points.
      p_center, v_center: (2, 2, 3) lumped contact centres, position [m] and
        velocity [m/s] (world).
      p_virtual, v_virtual: (2, 2, 2, 3) virtual points.
      cp: contact constants. ground: ground plane.
      opts: static options.
      surface: None (the plane ``ground``), or the (2, 2) heights and (2, 2, 3)
        normals of the terrain under the lumped contacts
        (:func:`terrain_surface`), which their virtual points share.

    Returns:
      (new state, ContactOutput).
    """
    if surface is None:
        n = nc = ground.normal
        depth = -height(p_center, ground)  # >= 0 penetrating
    else:
        depth, nc = -surface[0], surface[1]
        n = nc[..., None, :]  # (2, 2, 1, 3): each virtual point's normal
    # --- normal force per lumped contact (D.1)
    zdot = vec.dot(v_center, nc)  # + leaving the ground
    if opts.smooth_width > 0.0:
        s = opts.smooth_width * 1e-2
        depth_eff = s * jnp.logaddexp(0.0, depth / s)
    else:
        depth_eff = jnp.maximum(depth, 0.0)
    fac = 1.0 - zdot / cp.zdot_max
    linear = fac > 0.0  # where F_n depends on zdot (its damping part is implicit)
    if math.isfinite(opts.normal_factor_max):  # a bound: no zdot dependence above it
        linear = linear & (fac <= opts.normal_factor_max)
        fac = jnp.minimum(fac, opts.normal_factor_max)
    k_z = cp.k_z  # the default step's source stays as it was
    if opts.normal_stiffness_scale != 1.0:
        if not opts.normal_stiffness_scale > 0.0:
            raise ValueError("contact.normal_stiffness_scale must be > 0, got "
                             f"{opts.normal_stiffness_scale!r}")
        k_z = cp.k_z * opts.normal_stiffness_scale
    fn = k_z * depth_eff * jnp.maximum(0.0, fac)
    damping = jnp.where(linear, k_z * depth_eff / cp.zdot_max, 0.0)
    in_contact = depth > 0.0
    fn_pt = jnp.broadcast_to(0.5 * fn[..., None], fn.shape + (2,))  # (2, 2, 2) per point

    # --- tangential kinematics of the virtual points
    vn = vec.dot(v_virtual, n, keepdims=True)
    v_t = v_virtual - vn * n
    speed, v_dir = safe_norm(v_t)
    contact_pt = jnp.broadcast_to(in_contact[..., None], speed.shape)

    # --- mode transitions (D.2)
    def stick_force(anchor):
        dr = p_virtual - anchor
        dr = dr - vec.dot(dr, n, keepdims=True) * n
        _, e = safe_norm(dr)
        fac = 1.0 + vec.dot(e, v_t, keepdims=True) / cp.xdot_max
        if opts.stick_clamp:
            fac = jnp.maximum(fac, 0.0)
        return -0.5 * cp.k_x * dr * fac

    f_st_old = stick_force(state.anchor)
    f_st_mag, _ = safe_norm(f_st_old)
    was_stick = state.stick > 0.5
    breaks = f_st_mag > cp.mu_st * fn_pt
    catches = speed < cp.v_stick
    stick = jnp.where(was_stick, ~breaks, catches) & contact_pt
    new_anchor = jnp.where((stick & ~was_stick)[..., None], p_virtual, state.anchor)
    new_anchor = jnp.where(contact_pt[..., None], new_anchor, p_virtual)

    # --- tangential force with the new mode: a point that stays stuck keeps its
    # anchor (the force of the old anchor); one that just stuck is anchored where it
    # is (no spring force)
    f_stick = jnp.where(was_stick[..., None], f_st_old, 0.0)
    if opts.smooth_width > 0.0:
        slide_dir = v_t / jnp.sqrt(speed[..., None] ** 2 + opts.smooth_width**2)
    else:
        slide_dir = v_dir
    f_slide = -cp.mu_sl * fn_pt[..., None] * slide_dir
    f_t = jnp.where(stick[..., None], f_stick, f_slide)
    f_t = jnp.where(contact_pt[..., None], f_t, 0.0)
    f = f_t + fn_pt[..., None] * n  # (2, 2, 2, 3)

    # --- per-foot resultants: total force and free moment about the normal
    foot_force = jnp.sum(f, axis=(1, 2))
    w = fn_pt  # normal load of each point
    w_sum = jnp.sum(w, axis=(1, 2))
    cop = jnp.sum(w[..., None] * p_virtual, axis=(1, 2)) / jnp.maximum(w_sum, 1e-9)[:, None]
    lever = p_virtual - cop[:, None, None, :]
    moment = jnp.sum(vec.dot(jnp.cross(lever, f), n), axis=(1, 2))

    new_state = ContactState(stick=stick.astype(p_virtual.dtype), anchor=new_anchor)
    return new_state, ContactOutput(force=f, normal=fn, foot_force=foot_force,
                                    foot_moment=moment, damping=damping)
