"""Heel-strike bookkeeping and the steady-gait test (SG2013 Sec. III-B, spec F.2).

At every heel strike the positions of all segment edges (trunk top; per leg
hip, knee, ankle, heel, ball) are recorded relative to the touch-down point.
d_steady is the sum over edges of the norm of the change of these relative
positions between subsequent heel strikes. A step is steady when
d_steady <= 3 cm; walking is steady after 6 consecutive steady steps.

Left and right strikes are mirror images: by default ("mirror") each snapshot
is expressed in the striking leg's frame (lateral coordinate flipped for right
strikes, ipsilateral edges first) and consecutive strikes are compared;
"same_leg" compares each strike with the previous strike of the same leg.

The relative positions are expressed in the walker's heading frame at the
strike (x along the trunk's horizontal forward direction, y to its left) by
default (``frame="heading"``), so that the test does not depend on the
direction of walking over the ground: mirroring the lateral world coordinate
of a walker that goes straight but 1 degree off the x axis would add about
2 sin(1 deg) |r| per edge, which over the 11 edges exceeds the 3 cm threshold.
``frame="world"`` keeps the world axes [INFERRED F.2].
"""

from __future__ import annotations

import jax.numpy as jnp

from reflex_mjx import vec
from reflex_mjx.types import Array, static_field, struct


@struct
class SteadyOptions:
    """Static choices of the steady-gait test.

    Attributes:
      threshold: d_steady of a steady step [m] (0.03, SG2013).
      n_steps: consecutive steady steps that make steady walking (6, SG2013).
      compare: "mirror" (default) or "same_leg" ([UNRESOLVED] F.2).
      min_swing_time: a touchdown counts as a heel strike only after the foot
        was airborne this long [s] (filters contact chatter) [INFERRED].
      contact_threshold: foot load above which the foot touches [N].
      d_missing: d_steady reported before two strikes were compared [m].
      report: the d_steady of the non-steady cost branch: "last" (SG2013), "min"
        (the smallest so far) or "streak" (search shaping: the last d_steady plus
        ``threshold`` for each steady step the final streak lacks of ``n_steps``,
        so that longer runs of steady steps rank better; :func:`reported_d`).
      frame: "heading" (relative positions in the trunk's heading frame at the
        strike) or "world" (world axes) [INFERRED F.2].
    """

    threshold: float = static_field(default=0.03)
    n_steps: int = static_field(default=6)
    compare: str = static_field(default="mirror")
    min_swing_time: float = static_field(default=0.1)
    contact_threshold: float = static_field(default=0.0)
    d_missing: float = static_field(default=10.0)
    report: str = static_field(default="last")
    frame: str = static_field(default="heading")


@struct
class SteadyState:
    """Tracker state.

    Attributes:
      contact: (2,) foot contact at the previous step
      air_time: (2,) time since each foot left the ground [s]
      ground_time: (2,) time since each foot touched the ground (0 in the air) [s]
      snap: (2, n_edges, 3) last snapshot per slot (slot = leg for "same_leg";
        slot 0 only for "mirror") [m]
      has_snap: (2,) whether the slot holds a snapshot
      n_strikes: number of heel strikes
      streak: consecutive steady steps
      d_last: last d_steady [m]
      d_min: smallest d_steady so far [m]
      steady: 1.0 once ``n_steps`` consecutive steady steps occurred
      t_start: time of the strike that began the current streak [s]
      com_start: (2,) horizontal COM position at that strike [m]
      t_steady_start, com_steady_start: same, frozen for the streak that made
        the gait steady
    """

    contact: Array
    air_time: Array
    ground_time: Array
    snap: Array
    has_snap: Array
    n_strikes: Array
    streak: Array
    d_last: Array
    d_min: Array
    steady: Array
    t_start: Array
    com_start: Array
    t_steady_start: Array
    com_steady_start: Array


REPORTS = ("last", "min", "streak")


def reported_d(s: SteadyState, opts: SteadyOptions) -> Array:
    """The d_steady that the non-steady branch of the cost reports [m]
    (``opts.report``)."""
    if opts.report == "last":
        return s.d_last
    if opts.report == "min":
        return s.d_min
    if opts.report == "streak":
        missing = opts.n_steps - jnp.minimum(s.streak, opts.n_steps)
        return s.d_last + opts.threshold * missing.astype(s.d_last.dtype)
    raise ValueError(f"steady.report must be one of {REPORTS}, got {opts.report!r}")


def init(contact: Array, n_edges: int, opts: SteadyOptions, dtype=jnp.float32) -> SteadyState:
    z = jnp.zeros((), dtype)
    return SteadyState(
        contact=contact.astype(dtype),
        air_time=jnp.zeros(2, dtype),
        ground_time=jnp.zeros(2, dtype),
        snap=jnp.zeros((2, n_edges, 3), dtype),
        has_snap=jnp.zeros(2, dtype),
        n_strikes=jnp.zeros((), jnp.int32),
        streak=jnp.zeros((), jnp.int32),
        d_last=jnp.asarray(opts.d_missing, dtype),
        d_min=jnp.asarray(opts.d_missing, dtype),
        steady=z,
        t_start=z,
        com_start=jnp.zeros(2, dtype),
        t_steady_start=z,
        com_steady_start=jnp.zeros(2, dtype),
    )


def _snapshot(top: Array, legs: Array, leg: int, heading: Array | None = None) -> Array:
    """Edges (trunk top, ipsilateral leg, contralateral leg) relative to the
    striking heel, in the heading frame given by the unit horizontal forward
    vector ``heading`` (2,) (None = world axes), mirrored onto the left for
    right strikes: (11, 3) [m]."""
    origin = legs[leg, 3]  # heel of the striking leg
    order = (leg, 1 - leg)
    pts = jnp.concatenate([top[None], legs[order[0]], legs[order[1]]], axis=0) - origin
    if heading is not None:
        c, s = heading[0], heading[1]
        pts = jnp.stack([c * pts[:, 0] + s * pts[:, 1], -s * pts[:, 0] + c * pts[:, 1],
                         pts[:, 2]], axis=-1)
    if leg == 1:  # mirror right strikes onto the left
        pts = pts * jnp.array([1.0, -1.0, 1.0], pts.dtype)
    return pts


def update(s: SteadyState, contact: Array, top: Array, legs: Array, com_xy: Array,
           t: Array, dt: float, opts: SteadyOptions, heading: Array | None = None
           ) -> SteadyState:
    """Advance the tracker by one step.

    Args:
      s: tracker state.
      contact: (2,) current foot contact (0/1).
      top: (3,) trunk top position; legs: (2, 5, 3) leg edge positions [m].
      com_xy: (2,) horizontal COM position [m]; t: time [s]; dt: step [s].
      heading: (2,) unit horizontal forward direction of the trunk (used when
        ``opts.frame == "heading"``; None = the x axis).
    """
    if opts.frame not in ("heading", "world"):
        raise ValueError(f"steady.frame must be 'heading' or 'world', got {opts.frame!r}")
    if opts.frame == "world":
        heading = None
    contact = contact.astype(s.air_time.dtype)
    for leg in (0, 1):
        strike = (contact[leg] > 0.5) & (s.contact[leg] < 0.5) & (
            s.air_time[leg] >= opts.min_swing_time)
        snap = _snapshot(top, legs, leg, heading)
        slot = 0 if opts.compare == "mirror" else leg
        has = s.has_snap[slot] > 0.5
        d = jnp.sum(jnp.sqrt(jnp.sum((snap - s.snap[slot]) ** 2, axis=-1) + 1e-12))
        compared = strike & has
        is_steady = compared & (d <= opts.threshold)
        streak = jnp.where(strike, jnp.where(is_steady, s.streak + 1, 0), s.streak)
        new_streak_start = strike & ~is_steady
        t_start = jnp.where(new_streak_start, t, s.t_start)
        com_start = jnp.where(new_streak_start, com_xy, s.com_start)
        becomes_steady = (streak >= opts.n_steps) & (s.steady < 0.5)
        s = s.replace(
            snap=vec.set_row(s.snap, slot, jnp.where(strike, snap, s.snap[slot])),
            has_snap=vec.set_row(s.has_snap, slot, jnp.where(strike, 1.0, s.has_snap[slot])),
            n_strikes=s.n_strikes + strike.astype(jnp.int32),
            streak=streak,
            d_last=jnp.where(compared, d, s.d_last),
            d_min=jnp.where(compared, jnp.minimum(d, s.d_min), s.d_min),
            steady=jnp.where(becomes_steady, 1.0, s.steady),
            t_start=t_start,
            com_start=com_start,
            t_steady_start=jnp.where(becomes_steady, t_start, s.t_steady_start),
            com_steady_start=jnp.where(becomes_steady, com_start, s.com_steady_start),
        )
    air = jnp.where(contact > 0.5, 0.0, s.air_time + dt)
    ground = jnp.where(contact > 0.5, s.ground_time + dt, 0.0)
    return s.replace(contact=contact, air_time=air, ground_time=ground)
