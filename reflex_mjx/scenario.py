"""Scenarios: what the world does to a walker during a rollout, as data.

A scenario file (TOML, SI units) has an optional ``[terrain]`` table and at most one
``[push]`` table::

    [terrain]
    slope = 0.05            # incline as rise over run (+ uphill); 0 = level
    cross_slope = 0.0       # rise over run to the walker's left
    # ramp_start_m = 3.0    # a ramp from this distance ahead of the start [m]
    # ramp_slope = 0.05     #   that adds this rise over run (+ up)
    # step_at_m = 3.0       # a step at this distance [m]
    # step_height_m = 0.05  #   this high [m] (+ up, - down)
    # step_riser_m = 0.01   #   whose riser is a steep ramp this long [m]

    [task]
    v_tgt = [[0.0, 1.3], [10.0, 1.6]]  # target forward speed of the cost from each
                            # time on [[s, m/s], ...] (cost.v_schedule)

    [push]                  # a force pulse on the trunk's centre of mass
    direction = "forward"   # forward | backward | left | right, or [fwd, left, up]
    magnitude_n = 150.0     # [N]; or impulse_bws = 0.1 (body-weight seconds)
    duration_s = 0.1        # [s]
    start_s = 5.0           # [s]; or start_phase_pct = 30 (% of the gait cycle
    # leg = "left"          #   after a heel strike of this leg, the first one
    # after_s = 5.0         #   after after_s, found on the unperturbed walk)

The direction is in the trunk's heading frame of the moment. Pushes live in each
walker's state (:data:`reflex_mjx.sim.PUSH_FIELDS`), so a batch of walkers with
different pushes is one jitted call on every step kernel, and new values never
recompile. A plane alone is the batch's ground (:func:`reflex_mjx.sim.default_phys`);
a ramp or a step makes the terrain each walker's own (``SimState.terrain``,
:data:`reflex_mjx.contact.TERRAIN_FIELDS`), so a batch may also mix terrains
(:func:`run_scenarios`). Distances are along the world x axis, the walker's
initial heading, from its start at x = 0.

:func:`robustness_map` runs a grid of push magnitude x gait phase x start offset in
one call and reduces it to survival fraction, recovery steps and lateral COM
excursion per cell.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np

from reflex_mjx import constants

DIRECTIONS = {"forward": (1.0, 0.0, 0.0), "backward": (-1.0, 0.0, 0.0),
              "left": (0.0, 1.0, 0.0), "right": (0.0, -1.0, 0.0)}
MAX_SLOPE = 0.5  # rise over run (26.6 deg): steeper is refused
MAX_STEP_M = 0.3  # step height [m]: higher (or deeper) is refused
MIN_AHEAD_M = 0.5  # ramps and steps start this far ahead of the start or more [m]
_TOP = {"terrain", "push", "task"}
_TASK = {"v_tgt"}
_TERRAIN = {"slope", "cross_slope", "ramp_start_m", "ramp_slope", "step_at_m",
            "step_height_m", "step_riser_m"}
_PUSH = {"direction", "magnitude_n", "impulse_bws", "duration_s", "start_s",
         "start_phase_pct", "leg", "after_s"}


class ScenarioError(ValueError):
    """A scenario that cannot be run (one line says why)."""


@dataclasses.dataclass(frozen=True)
class Push:
    """A force pulse on the trunk COM.

    Attributes:
      direction: (3,) unit vector in the heading frame (forward, left, up).
      magnitude_n: force [N]. duration_s: [s].
      start_s: start time [s], or None when ``start_phase_pct`` gives it.
      start_phase_pct: start as % of the gait cycle after a heel strike of ``leg``
        (the first after ``after_s``), or None.
    """

    direction: tuple[float, float, float]
    magnitude_n: float
    duration_s: float
    start_s: float | None = None
    start_phase_pct: float | None = None
    leg: str = "left"
    after_s: float = 5.0


@dataclasses.dataclass(frozen=True)
class Scenario:
    """Terrain (rise over run; a ramp and a step, None where there is none) and an
    optional push."""

    slope: float = 0.0
    cross_slope: float = 0.0
    push: Push | None = None
    ramp_start_m: float | None = None
    ramp_slope: float = 0.0
    step_at_m: float | None = None
    step_height_m: float = 0.0
    step_riser_m: float = 0.01
    v_schedule: tuple = ()

    def sim_config(self, cfg):
        """``cfg`` with this scenario's v_tgt schedule in its cost (if it has one)."""
        from reflex_mjx import sim

        if not self.v_schedule:
            return cfg
        return sim.with_options(cfg, **{"cost.v_schedule": self.v_schedule})

    @property
    def has_terrain(self) -> bool:
        """Whether the ground is more than a plane (then each walker carries it)."""
        return self.ramp_start_m is not None or self.step_at_m is not None

    def terrain_row(self) -> tuple[float, ...]:
        """The walker's terrain row (:data:`reflex_mjx.contact.TERRAIN_FIELDS`)."""
        from reflex_mjx import contact

        far = contact.FAR
        return contact.terrain_row(
            self.slope, self.cross_slope,
            far if self.ramp_start_m is None else self.ramp_start_m, self.ramp_slope,
            far if self.step_at_m is None else self.step_at_m, self.step_height_m,
            self.step_riser_m)

    def phys(self, dtype=None):
        """The batch's physical parameters: the paper's, on this plane."""
        import jax.numpy as jnp

        from reflex_mjx import sim

        return sim.default_phys(dtype or jnp.float32, math.atan(self.slope),
                                math.atan(self.cross_slope))


def direction_vector(direction) -> tuple[float, float, float]:
    """A named direction or a 3-vector, as a unit vector (heading frame)."""
    if isinstance(direction, str):
        if direction not in DIRECTIONS:
            raise ScenarioError(f"push direction must be one of {sorted(DIRECTIONS)} or "
                                f"[forward, left, up], got {direction!r}")
        return DIRECTIONS[direction]
    v = np.asarray(direction, float)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) == 0:
        raise ScenarioError(f"push direction must be 3 finite numbers, not all 0, "
                            f"got {direction!r}")
    return tuple(float(x) for x in v / np.linalg.norm(v))


def _number(table: dict, key: str, where: str, positive: bool = False,
            nonneg: bool = False) -> float | None:
    if key not in table:
        return None
    x = table[key]
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        raise ScenarioError(f"{where}.{key} must be a finite number, got {x!r}")
    if positive and not x > 0:
        raise ScenarioError(f"{where}.{key} must be positive, got {x}")
    if nonneg and x < 0:
        raise ScenarioError(f"{where}.{key} must be >= 0, got {x}")
    return float(x)


def _table(raw: dict, name: str, known: set) -> dict:
    """The scenario's table ``name`` ({} if absent), with only ``known`` fields."""
    t = raw.get(name, {})
    if not isinstance(t, dict):
        raise ScenarioError(f"[{name}] must be a table")
    if set(t) - known:
        raise ScenarioError(f"unknown {name} field(s) {sorted(set(t) - known)} "
                            f"(known: {sorted(known)})")
    return t


def from_mapping(raw: dict, duration: float | None = None) -> Scenario:
    """A validated :class:`Scenario` from a parsed TOML table; with ``duration``, a
    push that starts after the end of the rollout is refused."""
    unknown = set(raw) - _TOP
    if unknown:
        raise ScenarioError(f"unknown scenario table(s) {sorted(unknown)} (known: "
                            f"{sorted(_TOP)})")
    terrain = _table(raw, "terrain", _TERRAIN)
    slope = _number(terrain, "slope", "terrain") or 0.0
    cross = _number(terrain, "cross_slope", "terrain") or 0.0
    ramp_x = _number(terrain, "ramp_start_m", "terrain")
    ramp = _number(terrain, "ramp_slope", "terrain")
    step_x = _number(terrain, "step_at_m", "terrain")
    step_h = _number(terrain, "step_height_m", "terrain")
    riser = _number(terrain, "step_riser_m", "terrain", positive=True)
    if (ramp_x is None) != (ramp is None):
        raise ScenarioError("a ramp needs both terrain.ramp_start_m and terrain.ramp_slope")
    if (step_x is None) != (step_h is None):
        raise ScenarioError("a step needs both terrain.step_at_m and terrain.step_height_m")
    if riser is not None and step_x is None:
        raise ScenarioError("terrain.step_riser_m without a step (terrain.step_at_m)")
    for name, v in (("ramp_start_m", ramp_x), ("step_at_m", step_x)):
        if v is not None and v < MIN_AHEAD_M:
            raise ScenarioError(f"terrain.{name} = {v} m: ramps and steps start at least "
                                f"{MIN_AHEAD_M} m ahead of the start (x = 0)")
    slopes = [("slope", slope), ("cross_slope", cross)]
    if ramp is not None:
        slopes += [("ramp_slope", ramp), ("slope + ramp_slope", slope + ramp)]
    for name, v in slopes:
        if abs(v) > MAX_SLOPE:
            raise ScenarioError(f"terrain.{name} = {v} is steeper than the walker can "
                                f"stand on (|rise over run| <= {MAX_SLOPE})")
    if step_h is not None and abs(step_h) > MAX_STEP_M:
        raise ScenarioError(f"terrain.step_height_m = {step_h} m is higher than a walker "
                            f"can step (|height| <= {MAX_STEP_M} m)")
    task = _table(raw, "task", _TASK)
    schedule = ()
    if "v_tgt" in task:
        from reflex_mjx import cost

        sched = task["v_tgt"]
        if (not isinstance(sched, list) or not sched
                or any(not isinstance(e, list) or len(e) != 2 for e in sched)):
            raise ScenarioError("task.v_tgt must be a list of [time_s, speed_mps] pairs")
        try:
            schedule = cost.check_schedule(sched)
        except (TypeError, ValueError) as e:
            raise ScenarioError(f"task.v_tgt: {e}") from None
        if duration is not None and schedule[-1][0] >= duration:
            raise ScenarioError(f"task.v_tgt changes at {schedule[-1][0]} s, after the end "
                                f"of the {duration} s rollout")
    push = None
    if "push" in raw:
        p = raw["push"]
        if isinstance(p, list):
            raise ScenarioError("one [push] table per scenario (a batch varies it)")
        if not isinstance(p, dict):
            raise ScenarioError("[push] must be a table")
        if set(p) - _PUSH:
            raise ScenarioError(f"unknown push field(s) {sorted(set(p) - _PUSH)} "
                                f"(known: {sorted(_PUSH)})")
        dur = _number(p, "duration_s", "push", positive=True)
        if dur is None:
            raise ScenarioError("push.duration_s is required")
        mag = _number(p, "magnitude_n", "push", nonneg=True)
        imp = _number(p, "impulse_bws", "push", nonneg=True)
        if (mag is None) == (imp is None):
            raise ScenarioError("give one of push.magnitude_n and push.impulse_bws")
        if mag is None:
            mag = imp * body_weight() / dur
        start = _number(p, "start_s", "push", nonneg=True)
        phase = _number(p, "start_phase_pct", "push", nonneg=True)
        if (start is None) == (phase is None):
            raise ScenarioError("give one of push.start_s and push.start_phase_pct")
        if phase is not None and phase >= 100:
            raise ScenarioError(f"push.start_phase_pct must be in [0, 100), got {phase}")
        leg = p.get("leg", "left")
        if leg not in constants.SIDE_NAMES:
            raise ScenarioError(f"push.leg must be one of {constants.SIDE_NAMES}, got {leg!r}")
        after = _number(p, "after_s", "push", nonneg=True)
        after = 5.0 if after is None else after
        first = start if start is not None else after
        if duration is not None and first >= duration:
            raise ScenarioError(f"the push starts at {first} s, after the end of the "
                                f"{duration} s rollout")
        push = Push(direction_vector(p.get("direction", "forward")), mag, dur, start, phase,
                    leg, after)
    return Scenario(slope, cross, push, ramp_x, ramp or 0.0, step_x, step_h or 0.0,
                    0.01 if riser is None else riser, schedule)


def load(path, duration: float | None = None) -> Scenario:
    """Read and validate a scenario file (see the module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"scenario file not found: {path}")
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{path}: malformed TOML ({e})") from None
    try:
        return from_mapping(raw, duration)
    except ScenarioError as e:
        raise ScenarioError(f"{path}: {e}") from None


def body_weight() -> float:
    """The walker's weight [N] (Table I masses)."""
    from reflex_mjx import model

    return float(model.make_spec(model.load_mj_model()).total_mass * constants.GRAVITY)


# ---------------------------------------------------------------------------
# push rows and batched rollouts
# ---------------------------------------------------------------------------
def push_row(direction, magnitude_n: float, start_s: float, duration_s: float) -> np.ndarray:
    """The (9,) ``SimState.push`` of one walker (:data:`reflex_mjx.sim.PUSH_FIELDS`)."""
    from reflex_mjx import sim

    row = np.zeros(len(sim.PUSH_FIELDS), np.float32)
    row[:3] = np.asarray(direction_vector(direction)) * magnitude_n
    row[3], row[4] = start_s, start_s + duration_s
    return row


def heel_strikes(vec, cfg, phys, duration: float, terrain=None) -> dict:
    """Heel-strike times [s] of both legs on the unperturbed walk
    ({"left": [...], "right": [...]}), and whether it fell; ``terrain``: the
    walker's terrain row, if any."""
    from reflex_mjx import api, gait

    res = api.simulate(vec, duration=duration, cfg=cfg, record_every=4, phys=phys,
                       terrain=terrain)
    ev = gait.events(res.record)
    return {"heel_strikes": ev["heel_strikes"], "fell": res.summary["fell"]}


def phase_starts(strikes: list[float], phase_pct: float, after_s: float, offsets: int
                 ) -> list[float]:
    """Start times [s] at ``phase_pct`` of the gait cycle after the first ``offsets``
    heel strikes of one leg after ``after_s`` (the cycle is the time to the next
    strike of the same leg)."""
    hs = [t for t in strikes if t >= after_s]
    if len(hs) < offsets + 1:
        raise ScenarioError(f"the unperturbed walk has {len(hs)} heel strikes of this leg "
                            f"after {after_s} s; {offsets + 1} are needed (a longer rollout "
                            "or an earlier after_s)")
    return [hs[k] + phase_pct / 100.0 * (hs[k + 1] - hs[k]) for k in range(offsets)]


def _check_push_end(t_start: float, push_duration: float, duration: float) -> None:
    if t_start + push_duration >= duration:
        raise ScenarioError(f"the push ({t_start:.2f}-{t_start + push_duration:.2f} s) ends "
                            f"after the {duration} s rollout")


def resolve_push(sc: Scenario, vec, cfg, phys, duration: float) -> np.ndarray | None:
    """The (9,) push row of a scenario's push (None without one); a push given by
    gait phase is placed on the unperturbed walk's heel strikes."""
    p = sc.push
    if p is None:
        return None
    start = p.start_s
    if start is None:
        ref = heel_strikes(vec, cfg, phys, duration,
                           sc.terrain_row() if sc.has_terrain else None)
        start = phase_starts(ref["heel_strikes"][p.leg], p.start_phase_pct, p.after_s, 1)[0]
    _check_push_end(start, p.duration_s, duration)
    return push_row(p.direction, p.magnitude_n, start, p.duration_s)


def run_pushes(vec, cfg, phys, pushes: np.ndarray, duration: float,
               step_kernel: str = "auto") -> dict:
    """Summaries (numpy, leading axis N) of N walkers with parameters ``vec`` and
    the (N, 9) push rows ``pushes``: one jitted call (the step kernel that
    ``step_kernel`` selects, else the vmapped XLA step). ``cfg`` gets
    ``pushes=True``."""
    import jax
    import jax.numpy as jnp

    from reflex_mjx import population, sim

    cfg = sim.with_options(cfg, pushes=True)
    env = sim.make_env(cfg)
    n_steps = sim.n_steps_for(duration, cfg.dt)
    pv = jnp.asarray(np.tile(np.asarray(vec, np.float32), (len(pushes), 1)))
    rows = jnp.asarray(pushes, jnp.float32)
    run = population.make_push_run(env, phys, n_steps, step_kernel, len(pushes))
    return jax.device_get(jax.jit(run)(pv, rows))


def run_scenarios(vecs, cfg, scenarios: list[Scenario], duration: float,
                  step_kernel: str = "auto") -> dict:
    """Summaries (numpy, leading axis N) of N walkers, walker k with parameters
    ``vecs[k]`` ((N, 48), or one (48,) vector for all) in ``scenarios[k]``: one
    jitted call. Where the scenarios differ in their plane or any has a ramp or
    a step, every walker carries its terrain row (``cfg.terrain``); pushes given by
    gait phase are placed on each scenario's unperturbed walk first."""
    import jax
    import jax.numpy as jnp

    from reflex_mjx import population, sim

    if not scenarios:
        raise ScenarioError("no scenarios to run")
    vecs = np.asarray(vecs, np.float32)
    if vecs.ndim == 1:
        vecs = np.tile(vecs, (len(scenarios), 1))
    if len(vecs) != len(scenarios):
        raise ScenarioError(f"{len(vecs)} parameter vectors for {len(scenarios)} scenarios")
    if len({sc.v_schedule for sc in scenarios}) > 1:
        raise ScenarioError("the scenarios of one batch share their v_tgt schedule (it is "
                            "part of the compiled cost)")
    cfg = scenarios[0].sim_config(cfg)
    planes = {(sc.slope, sc.cross_slope) for sc in scenarios}
    terrain = len(planes) > 1 or any(sc.has_terrain for sc in scenarios)
    pushes = any(sc.push is not None for sc in scenarios)
    if not (terrain or pushes):  # one plane, nothing else: the plain batch
        from reflex_mjx import api

        return api.simulate_batch(vecs, duration, cfg, scenarios[0].phys(), step_kernel)
    rows = np.zeros((len(scenarios), len(sim.PUSH_FIELDS)), np.float32)
    for k, sc in enumerate(scenarios):
        if sc.push is not None:
            rows[k] = resolve_push(sc, vecs[k], cfg, sc.phys(), duration)
    phys = sim.default_phys() if terrain else scenarios[0].phys()
    cfg = sim.with_options(cfg, terrain=terrain, pushes=pushes)
    trows = np.array([sc.terrain_row() for sc in scenarios], np.float32)
    env = sim.make_env(cfg)
    run = population.make_scenario_run(env, phys, sim.n_steps_for(duration, cfg.dt),
                                       step_kernel, len(scenarios))
    return jax.device_get(jax.jit(run)(jnp.asarray(vecs), jnp.asarray(rows),
                                       jnp.asarray(trows)))


def robustness_map(vec, cfg, direction, magnitudes, phases, offsets: int = 4,
                   duration: float = 10.0, push_duration: float = 0.1, leg: str = "left",
                   after_s: float = 3.0, slope: float = 0.0, step_kernel: str = "auto",
                   progress=print) -> list[dict]:
    """Survival over a grid of push magnitude [N] x start phase [% gait cycle], each
    cell from ``offsets`` start strides, all in one batched call.

    Every pushed walker has an unpushed twin with the same start (same phase and
    offset, 0 N) in the same batch. Returns one dict per cell: magnitude_n,
    phase_pct, n, survival (fraction that did not fall), recovered (fraction steady
    at the end), recovery_steps (median over the recovered; NaN if none),
    max_lateral_m (median over the walkers of the largest lateral COM excursion
    after the push start, less the twin's: the trunk heading that measures "lateral"
    drifts from the walking direction by a few degrees, which the difference
    cancels), ref_survival and ref_recovered (the twins')."""
    import time

    if offsets < 1:
        raise ScenarioError("offsets must be >= 1")
    if any(m < 0 for m in magnitudes):
        raise ScenarioError("push magnitudes must be >= 0 N")
    if any(not 0 <= p < 100 for p in phases):
        raise ScenarioError("phases must be in [0, 100) % of the gait cycle")
    if after_s >= duration:
        raise ScenarioError(f"pushes after {after_s} s do not start before the end of the "
                            f"{duration} s rollout")
    sc = Scenario(slope=slope)
    phys = sc.phys()
    t0 = time.time()
    ref = heel_strikes(vec, cfg, phys, duration)
    if ref["fell"]:
        raise ScenarioError("the unperturbed walker falls: a robustness map needs a gait "
                            "that walks the whole rollout")
    strikes = ref["heel_strikes"][leg]
    cells, rows, twins = [], [], []
    starts = {ph: phase_starts(strikes, ph, after_s, offsets) for ph in phases}
    for ph in phases:  # the unpushed twins first: one per phase and offset
        for t_start in starts[ph]:
            _check_push_end(t_start, push_duration, duration)
            twins.append(push_row(direction, 0.0, t_start, push_duration))
    for m in magnitudes:
        for ph in phases:
            for t_start in starts[ph]:
                rows.append(push_row(direction, m, t_start, push_duration))
            cells.append((m, ph))
    n_twin = len(twins)
    rows = twins + rows
    progress(f"robustness map: {len(rows)} walkers ({n_twin} unpushed twins, "
             f"{len(magnitudes)} magnitudes x {len(phases)} phases x {offsets} offsets), "
             f"reference walk {time.time() - t0:.1f} s")
    t1 = time.time()
    out = run_pushes(vec, cfg, phys, np.stack(rows), duration, step_kernel)
    progress(f"batched rollout of {len(rows)} x {duration} s in {time.time() - t1:.1f} s")
    def part(key, dtype=float):
        a = np.asarray(out[key], dtype)
        return (a[:n_twin].reshape(len(phases), offsets),
                a[n_twin:].reshape(len(cells), offsets))

    (fell0, fell), (st0, steady) = part("fell", bool), part("steady", bool)
    _, rec = part("recovery_steps")
    lat0, lat = part("push_max_lateral_m")
    res = []
    for k, (m, ph) in enumerate(cells):
        j = list(phases).index(ph)
        r = rec[k][np.isfinite(rec[k])]
        res.append({"magnitude_n": float(m), "phase_pct": float(ph), "n": offsets,
                    "survival": float(np.mean(~fell[k])),
                    "recovered": float(np.mean(steady[k])),
                    "recovery_steps": float(np.median(r)) if r.size else float("nan"),
                    "max_lateral_m": float(np.median(lat[k] - lat0[j])),
                    "ref_survival": float(np.mean(~fell0[j])),
                    "ref_recovered": float(np.mean(st0[j]))})
    return res


CSV_FIELDS = ("magnitude_n", "phase_pct", "n", "survival", "recovered", "recovery_steps",
              "max_lateral_m", "ref_survival", "ref_recovered")


def write_csv(path, cells: list[dict]) -> None:
    """One row per cell (:data:`CSV_FIELDS`)."""
    import csv

    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS)
        w.writeheader()
        for c in cells:
            w.writerow({k: c[k] for k in CSV_FIELDS})


def plot_map(path, cells: list[dict], title: str = "") -> None:
    """Heat map of the survival fraction over magnitude x phase."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mags = sorted({c["magnitude_n"] for c in cells})
    phs = sorted({c["phase_pct"] for c in cells})
    grid = np.full((len(mags), len(phs)), np.nan)
    for c in cells:
        grid[mags.index(c["magnitude_n"]), phs.index(c["phase_pct"])] = c["survival"]
    fig, ax = plt.subplots(figsize=(1.2 + 0.7 * len(phs), 1.2 + 0.45 * len(mags)))
    im = ax.imshow(grid, origin="lower", aspect="auto", vmin=0, vmax=1, cmap="viridis")
    ax.set_xticks(range(len(phs)), [f"{p:g}" for p in phs])
    ax.set_yticks(range(len(mags)), [f"{m:g}" for m in mags])
    for i in range(len(mags)):
        for j in range(len(phs)):
            ax.text(j, i, f"{grid[i, j]:.2f}", ha="center", va="center", fontsize=7,
                    color="w" if grid[i, j] < 0.5 else "k")
    ax.set_xlabel("push start [% gait cycle after a heel strike]")
    ax.set_ylabel("push force [N]")
    ax.set_title(title, fontsize=9)
    fig.colorbar(im, ax=ax, label="survival fraction")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
