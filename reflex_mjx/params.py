"""The 48 optimized parameters: names, nominal values, bounds, units, files.

The shipped table ``assets/params/geyer_herr_2010.toml`` is the single source of
the parameter names, their order, nominal values and bounds: one TOML table per
parameter with ``value``, ``lo``, ``hi``, ``unit``, ``symbol``, ``group``
(``sagittal`` | ``lateral`` | ``initial``) and ``source``.

A parameter vector is a ``(48,)`` array in table order. Parameter *files* given
by users may be

* TOML: ``[NAME] value = ...`` tables (other keys ignored) or ``NAME = value``;
* JSON: ``{"params": {NAME: value, ...}}``, ``{NAME: value, ...}`` or
  ``{"vector": [48 numbers]}``.

Names missing from a file keep their nominal value; unknown names, NaN and values
outside ``[lo, hi]`` are errors (:class:`ParamError`, one line each).

A file may also name the model options it was found with, so that it is
re-simulated under the same model: a TOML table ``[sim_options]`` (or a JSON
object ``"sim_options"``) of ``"group.option" = value`` entries, e.g.
``"contact.legs" = "shanks"`` (:func:`load_sim_options`; the command line's
``--set`` overrides them).

References:
  [GH2010] Geyer & Herr 2010, IEEE TNSRE 18(3). [SG2013] Song & Geyer 2013.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tempfile
import tomllib
from collections.abc import Mapping
from pathlib import Path

import numpy as np

ASSETS = Path(__file__).resolve().parent.parent / "assets"
NOMINAL_PATH = ASSETS / "params" / "geyer_herr_2010.toml"
GROUPS = ("sagittal", "lateral", "initial")


class ParamError(ValueError):
    """A bad parameter file or vector; the message is one line."""


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """One optimized parameter.

    Attributes:
      name: identifier used in files and code.
      value: nominal value [unit].
      lo, hi: search bounds [unit].
      unit: SI unit string ("1" = dimensionless).
      symbol: symbol of the source paper.
      group: "sagittal", "lateral" or "initial".
      source: where the nominal value comes from.
    """

    name: str
    value: float
    lo: float
    hi: float
    unit: str
    symbol: str
    group: str
    source: str


@dataclasses.dataclass(frozen=True)
class ParamTable:
    """Ordered, immutable table of :class:`ParamSpec`."""

    specs: tuple[ParamSpec, ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.specs)

    @property
    def nominal(self) -> np.ndarray:
        return np.array([s.value for s in self.specs])

    @property
    def lo(self) -> np.ndarray:
        return np.array([s.lo for s in self.specs])

    @property
    def hi(self) -> np.ndarray:
        return np.array([s.hi for s in self.specs])

    def __len__(self) -> int:
        return len(self.specs)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise ParamError(f"unknown parameter name {name!r}") from None

    def mask(self, groups: tuple[str, ...]) -> np.ndarray:
        """Boolean (n,) mask of the parameters whose group is in ``groups``."""
        for g in groups:
            if g not in GROUPS:
                raise ParamError(f"unknown parameter group {g!r}; use {GROUPS}")
        return np.array([s.group in groups for s in self.specs])


def _read_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise ParamError(f"{path}: malformed TOML ({e})") from None


def load_table(path: str | os.PathLike = NOMINAL_PATH) -> ParamTable:
    """Read a full parameter table (value, bounds, units) from TOML."""
    path = Path(path)
    if not path.is_file():
        raise ParamError(f"parameter table not found: {path}")
    raw = _read_toml(path)
    specs = []
    for name, entry in raw.items():
        if not isinstance(entry, Mapping):
            raise ParamError(f"{path}: entry {name!r} is not a table")
        try:
            spec = ParamSpec(
                name=name,
                value=float(entry["value"]),
                lo=float(entry["lo"]),
                hi=float(entry["hi"]),
                unit=str(entry.get("unit", "1")),
                symbol=str(entry.get("symbol", name)),
                group=str(entry.get("group", "sagittal")),
                source=str(entry.get("source", "")),
            )
        except KeyError as e:
            raise ParamError(f"{path}: entry {name!r} lacks {e.args[0]!r}") from None
        if not spec.lo <= spec.value <= spec.hi:
            raise ParamError(f"{path}: {name} = {spec.value} outside [{spec.lo}, {spec.hi}]")
        specs.append(spec)
    return ParamTable(tuple(specs))


def with_bounds(table: ParamTable, bounds) -> ParamTable:
    """The table with the search bounds of some parameters narrowed.

    Args:
      table: the parameter table.
      bounds: ((name, lo, hi), ...) or {name: (lo, hi)} [unit]; each range must
        lie inside the table's own [lo, hi] (files found with narrowed bounds stay
        valid under the shipped table) and have lo < hi.

    Returns:
      A new table; the nominal values are clipped into the new ranges.

    Raises:
      ParamError: an unknown name, a range outside the table's or an empty one.
    """
    items = bounds.items() if isinstance(bounds, Mapping) else (
        (b[0], tuple(b[1:])) for b in bounds)
    new = {}
    for name, rng in items:
        s = table.specs[table.index(name)]
        if len(rng) != 2:
            raise ParamError(f"bounds of {name}: give (lo, hi), got {rng!r}")
        lo, hi = float(rng[0]), float(rng[1])
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ParamError(f"bounds of {name}: need finite lo < hi, got [{lo:g}, {hi:g}]")
        if lo < s.lo or hi > s.hi:
            raise ParamError(f"bounds of {name}: [{lo:g}, {hi:g}] is not inside the "
                             f"table's [{s.lo:g}, {s.hi:g}]")
        new[name] = dataclasses.replace(s, lo=lo, hi=hi, value=min(max(s.value, lo), hi))
    return ParamTable(tuple(new.get(s.name, s) for s in table.specs))


_DEFAULT_TABLE: ParamTable | None = None


def default_table() -> ParamTable:
    """The shipped table (cached)."""
    global _DEFAULT_TABLE
    if _DEFAULT_TABLE is None:
        _DEFAULT_TABLE = load_table(NOMINAL_PATH)
    return _DEFAULT_TABLE


def validate(vec, table: ParamTable | None = None) -> np.ndarray:
    """Check length, finiteness and bounds of a parameter vector.

    Args:
      vec: (n,) parameter values in table order [SI].
      table: parameter table (default: shipped table).

    Returns:
      The vector as a float64 numpy array.

    Raises:
      ParamError: wrong length, NaN/inf, or a value outside its bounds.
    """
    table = table or default_table()
    v = np.asarray(vec, dtype=np.float64)
    if v.ndim != 1 or v.shape[0] != len(table):
        raise ParamError(
            f"parameter vector has shape {v.shape}, expected ({len(table)},)"
        )
    for s, x in zip(table.specs, v, strict=True):
        if not math.isfinite(x):
            raise ParamError(f"parameter {s.name} is {x}")
        # bounds are checked with a small relative slack for round-tripped files
        tol = 1e-9 * max(1.0, abs(s.hi - s.lo))
        if x < s.lo - tol or x > s.hi + tol:
            raise ParamError(f"parameter {s.name} = {x:g} outside [{s.lo:g}, {s.hi:g}]")
    return v


SIM_OPTIONS = "sim_options"
# option groups that change the model (written into an optimizer's best file);
# cost and steady options are choices of the search, not of the model
MODEL_OPTION_GROUPS = ("contact", "reflex", "muscle", "energy", "fall")


def from_mapping(values: Mapping[str, float], table: ParamTable | None = None) -> np.ndarray:
    """Vector from a name -> value mapping; missing names keep their nominal value
    (a ``sim_options`` entry is not a parameter and is skipped)."""
    table = table or default_table()
    v = table.nominal.copy()
    for name, x in values.items():
        if name == SIM_OPTIONS:
            continue
        i = table.index(name)
        if isinstance(x, Mapping):
            if "value" not in x:
                raise ParamError(f"parameter {name!r} has no 'value'")
            x = x["value"]
        try:
            v[i] = float(x)
        except (TypeError, ValueError):
            raise ParamError(f"parameter {name!r} has non-numeric value {x!r}") from None
    return validate(v, table)


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ParamError(f"{path}: malformed JSON ({e.msg} at line {e.lineno})") from None


def load(path: str | os.PathLike, table: ParamTable | None = None) -> np.ndarray:
    """Load a parameter file (TOML or JSON, see module doc) into a validated vector."""
    table = table or default_table()
    path = Path(path)
    if not path.is_file():
        raise ParamError(f"parameter file not found: {path}")
    if path.suffix.lower() == ".json":
        raw = _read_json(path)
        if not isinstance(raw, Mapping):
            raise ParamError(f"{path}: expected a JSON object")
        if "vector" in raw:
            return validate(raw["vector"], table)
        raw = raw.get("params", raw)
        if not isinstance(raw, Mapping):
            raise ParamError(f"{path}: 'params' must be an object")
        return from_mapping(raw, table)
    if path.suffix.lower() == ".toml":
        return from_mapping(_read_toml(path), table)
    raise ParamError(f"{path}: unsupported parameter file type (use .toml or .json)")


def load_sim_options(path: str | os.PathLike) -> dict:
    """The ``sim_options`` a parameter file names ({"group.option": value}; {} when
    it names none)."""
    path = Path(path)
    if not path.is_file():
        raise ParamError(f"parameter file not found: {path}")
    if path.suffix.lower() == ".json":
        raw = _read_json(path)
        opts = raw.get(SIM_OPTIONS, {}) if isinstance(raw, Mapping) else {}
    else:
        opts = _read_toml(path).get(SIM_OPTIONS, {})
    if not isinstance(opts, Mapping):
        raise ParamError(f"{path}: {SIM_OPTIONS} must be a table of option = value")
    return {str(k): (tuple(v) if isinstance(v, list) else v) for k, v in opts.items()}


def save(path: str | os.PathLike, vec, table: ParamTable | None = None,
         header: str = "", sim_options: Mapping | None = None) -> None:
    """Write a vector as a full parameter table (TOML or JSON), atomically, with
    the model options to re-simulate it under (``sim_options``, optional)."""
    table = table or default_table()
    v = validate(vec, table)
    path = Path(path)
    opts = dict(sim_options or {})
    if path.suffix.lower() == ".json":
        doc = {
            "comment": header,
            "params": {s.name: float(x) for s, x in zip(table.specs, v, strict=True)},
            "units": {s.name: s.unit for s in table.specs},
        }
        if opts:
            doc[SIM_OPTIONS] = opts
        body = json.dumps(doc, indent=1)
    else:
        import tomli_w

        doc = {SIM_OPTIONS: opts} if opts else {}
        for s, x in zip(table.specs, v, strict=True):
            doc[s.name] = {"value": float(x), "lo": s.lo, "hi": s.hi, "unit": s.unit,
                           "symbol": s.symbol, "group": s.group, "source": s.source}
        comment = "".join(f"# {ln}\n" for ln in header.splitlines())
        body = comment + ("\n" if comment else "") + tomli_w.dumps(doc)
    atomic_write_text(path, body)


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file and rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(fd, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def as_dict(vec, table: ParamTable | None = None) -> dict:
    """Name -> scalar view of a (48,) vector (traceable; no copies of data)."""
    table = table or default_table()
    return {name: vec[i] for i, name in enumerate(table.names)}


def to_unit(vec, table: ParamTable | None = None):
    """Map values to the unit cube: (v - lo) / (hi - lo)."""
    table = table or default_table()
    return (vec - table.lo) / (table.hi - table.lo)


def from_unit(z, table: ParamTable | None = None):
    """Inverse of :func:`to_unit`, clipped to the bounds (works on jax arrays)."""
    table = table or default_table()
    lo, hi = table.lo, table.hi
    z = z.clip(0.0, 1.0)
    return lo + (hi - lo) * z
