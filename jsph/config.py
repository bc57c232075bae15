"""TOML scene configuration -> validated frozen dataclasses.

Every field has a type and an allowed range; unknown keys, wrong types and values out
of range raise :class:`ConfigError` with one line naming the field, the value and what
is allowed. ``--set section.key=value`` overrides use TOML syntax for the value.

Keys follow the seed paper's names (Mollaie Nia et al., Table 1): ``dx``, ``kappa``
(h = kappa dx), ``beta``, ``rho0``, ``c``, ``courant``, ``dt_max``, ``t_end``.
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .state import DTYPES, FREE_SURFACE_MODES, SCHEMES, SOURCE_TERMS

SCENE_KINDS = ("dam_break", "hydrostatic")

#: the ``Params`` leaves a sweep or a calibration may vary, and the config key of each
PARAM_KEYS = {
    "c": "physics.c", "beta": "physics.beta", "kappa": "physics.kappa", "nu": "physics.nu",
    "gravity": "physics.gravity", "courant": "time.courant", "dt_max": "time.dt_max",
    "relaxation_time": "solver.relaxation_time", "art_visc": "solver.artificial_viscosity",
    "sound_speed": "solver.sound_speed", "shifting": "solver.shifting"}
#: per-step series a calibration can observe (and ``probe:NAME`` for a probe)
OBSERVABLES = ("front", "column_height", "sediment_front", "sediment_centroid_x",
               "sediment_centroid_y")
CALIBRATION_TARGETS = ("synthetic", "martin_moyce")
OPTIMIZERS = ("adam", "sgd")


class ConfigError(ValueError):
    """A configuration problem, reported as one line naming the field."""


def _spec(default, *, lo=None, hi=None, lo_open=False, hi_open=False, choices=None,
          optional=False, shape=None, doc=""):
    meta = dict(lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, choices=choices,
                optional=optional, shape=shape, doc=doc)
    if isinstance(default, dict):  # a table-valued key ({name: ...}), empty by default
        return field(default_factory=dict, metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class SceneConfig:
    kind: str = _spec("dam_break", choices=SCENE_KINDS, doc="scene builder")
    dx: float = _spec(0.008, lo=0.0, hi=1.0, lo_open=True, doc="particle spacing, m")
    column_width: float = _spec(0.144, lo=0.0, lo_open=True, doc="water column width a, m")
    column_height: float = _spec(0.288, lo=0.0, lo_open=True, doc="water column height, m")
    tank_width: float = _spec(0.584, lo=0.0, lo_open=True, doc="tank width, m")
    wall_height: float = _spec(0.8, lo=0.0, lo_open=True, doc="height of the side walls, m")
    lid: bool = _spec(True, doc="close the tank with a lid at wall_height")
    wall_layers: int = _spec(3, lo=3, hi=8, doc="layers of wall particles")
    jitter: float = _spec(0.0, lo=0.0, hi=0.1, doc="random initial offset, units of dx")
    seed: int = _spec(0, lo=0, doc="random seed of the jitter")


@dataclass(frozen=True)
class PhysicsConfig:
    rho0: float = _spec(1000.0, lo=0.0, lo_open=True, doc="fluid reference density, kg/m^3")
    c: float = _spec(1.0, lo=0.0, hi=100.0, lo_open=True, doc="sediment/fluid density ratio")
    gravity: float = _spec(9.81, lo=0.0, hi=100.0, doc="gravity magnitude (acts in -y), m/s^2")
    nu: float = _spec(1.0e-6, lo=0.0, hi=1.0, doc="kinematic viscosity, m^2/s")
    kappa: float = _spec(1.3, lo=1.0, hi=2.0, doc="h = kappa dx")
    beta: float = _spec(0.95, lo=0.0, hi=1.0, lo_open=True, doc="free-surface threshold")


@dataclass(frozen=True)
class TimeConfig:
    courant: float = _spec(0.1, lo=0.0, hi=1.0, lo_open=True, doc="Courant number on dx")
    dt_max: float = _spec(1.0e-3, lo=0.0, hi=0.1, lo_open=True, doc="time-step cap, s")
    t_end: float = _spec(1.0, lo=0.0, hi=1000.0, lo_open=True, doc="end time, s")
    frame_interval: float = _spec(0.01, lo=0.0, hi=1000.0, lo_open=True, doc="frame spacing, s")


@dataclass(frozen=True)
class SolverConfig:
    scheme: str = _spec("jsph", choices=SCHEMES,
                        doc="stages of the step: jsph (validated) or seed (the paper as written)")
    source: str = _spec("mixed", choices=SOURCE_TERMS, doc="PPE source term")
    relaxation_time: float | None = _spec(
        None, lo=0.0, lo_open=True, optional=True,
        doc="density relaxation time of the mixed source, s (default 1.5 dx / sqrt(2 g H))")
    free_surface: str = _spec("hard", choices=FREE_SURFACE_MODES,
                              doc="free-surface indicator: hard threshold or soft sigmoid")
    soft_width: float = _spec(0.01, lo=0.0, hi=0.2, lo_open=True,
                              doc="width k of the soft indicator, in sigma0 (soft mode)")
    cg_tol: float = _spec(1.0e-4, lo=0.0, hi=0.1, lo_open=True, doc="CG relative tolerance")
    cg_maxiter: int = _spec(2000, lo=1, hi=100000, doc="CG iteration cap")
    dtype: str = _spec("float32", choices=DTYPES, doc="floating-point precision")
    neighbor_capacity: int | None = _spec(None, lo=4, hi=1024, optional=True,
                                          doc="neighbour slots K (default: estimated)")
    kappa_max: float | None = _spec(None, lo=1.0, hi=2.5, optional=True,
                                    doc="largest kappa the neighbour list supports (default physics.kappa)")
    skin: float | None = _spec(None, lo=0.1, hi=5.0, optional=True,
                               doc="Verlet skin of the neighbour list, in dx (default "
                                   "max(0.5, 2.5 (time.courant + 0.1)))")
    artificial_viscosity: float = _spec(0.1, lo=0.0, hi=10.0,
                                        doc="Monaghan alpha between approaching water pairs")
    sound_speed: float | None = _spec(None, lo=0.0, lo_open=True, optional=True,
                                      doc="AV reference speed, m/s (default 10 sqrt(2 g H))")
    shifting: float = _spec(1.0, lo=0.0, hi=100.0, doc="Fickian shifting coefficient A (0: off)")


@dataclass(frozen=True)
class SedimentConfig:
    boxes: tuple = _spec((), shape="boxes",
                         doc="sediment boxes [[x_min, x_max, y_min, y_max], ...] inside the water, m")
    bottom_layer: float = _spec(0.0, lo=0.0, doc="sediment layer at the bottom of the water, m thick")
    random_fraction: float = _spec(0.0, lo=0.0, hi=1.0, doc="random fraction of the water made sediment")
    seed: int = _spec(0, lo=0, doc="random seed of random_fraction")


@dataclass(frozen=True)
class OutputConfig:
    snapshot_times: tuple = _spec((0.0, 0.2, 0.4, 0.6, 0.8, 1.0), doc="PNG snapshot times, s")
    vtk: bool = _spec(True, doc="write ParaView VTK frames")


@dataclass(frozen=True)
class ProbeConfig:
    """One ``[[probes]]`` entry (see :mod:`jsph.probes`)."""
    name: str = _spec(None, doc="probe name: the column of probes.csv (letters, digits, _ . -)")
    kind: str = _spec(None, choices=("pressure", "level"),
                      doc="pressure: wall-pressure sensor (Pa); level: water depth at x (m)")
    position: tuple = _spec(None, shape="point",
                            doc="[x, y]: pressure: centre of the sensor face; level: x, and y "
                                "the bottom the depth is measured from, m")
    size: float | None = _spec(None, lo=0.0, lo_open=True, optional=True,
                               doc="sensor face length (pressure) or window (level), m "
                                   "(default scene.dx)")


@dataclass(frozen=True)
class CalibrateConfig:
    """``[calibrate]``: what ``jsph calibrate`` fits, to what, and how (see :mod:`jsph.calibrate`)."""
    bounds: dict = _spec({}, shape="bounds",
                         doc="parameters to fit and their bounds, {name = [lo, hi]} (start "
                             "values: the config's)")
    target: str = _spec("synthetic", choices=CALIBRATION_TARGETS,
                        doc="what is fitted: synthetic (a run with the parameters of "
                            "calibrate.true, observed at calibrate.times) or martin_moyce (the "
                            "front against Table 2, aligned at Z = 1.44)")
    true: dict = _spec({}, shape="values",
                       doc="the synthetic target's parameters, {name = value} (the rest as the config)")
    observables: tuple = _spec(("front",), shape="names", choices=OBSERVABLES,
                               doc="observed per-step series (probe:NAME for a probe)")
    times: tuple = _spec((), shape="times",
                         doc="observation times of a synthetic target, s")
    optimizer: str = _spec("adam", choices=OPTIMIZERS, doc="optax optimiser")
    learning_rate: float = _spec(0.1, lo=0.0, hi=10.0, lo_open=True,
                                 doc="optimiser step on the unbounded variable of each parameter")
    decay_steps: int = _spec(0, lo=0, hi=100000,
                             doc="the learning rate is multiplied by decay_rate every decay_steps "
                                 "iterations (0: constant)")
    decay_rate: float = _spec(0.5, lo=0.0, hi=1.0, lo_open=True, doc="learning-rate decay factor")
    b1: float = _spec(0.9, lo=0.0, hi=1.0, hi_open=True, doc="Adam's first-moment decay")
    iterations: int = _spec(50, lo=1, hi=100000, doc="optimiser iterations")
    max_steps: int | None = _spec(None, lo=1, hi=10_000_000, optional=True,
                                  doc="steps each rollout scans (default 1.5 x the start run's)")
    checkpoint_chunk: int = _spec(0, lo=0, hi=1_000_000,
                                  doc="steps per checkpointed chunk of the rollout (nested "
                                      "checkpointing: the gradient stores a state per chunk, not "
                                      "per step; about sqrt(max_steps) for long horizons; 0: per step)")


PROBE_NAME_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_.-")


@dataclass(frozen=True)
class Config:
    scene: SceneConfig = field(default_factory=SceneConfig)
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    time: TimeConfig = field(default_factory=TimeConfig)
    solver: SolverConfig = field(default_factory=SolverConfig)
    sediment: SedimentConfig = field(default_factory=SedimentConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    calibrate: CalibrateConfig = field(default_factory=CalibrateConfig)
    probes: tuple = ()  #: ProbeConfig entries, ``[[probes]]``

    def to_dict(self) -> dict:
        out = {}
        for sec in dataclasses.fields(self):
            if sec.name == "probes":
                continue
            out[sec.name] = {k: (list(v) if isinstance(v, tuple) else v)
                             for k, v in dataclasses.asdict(getattr(self, sec.name)).items()}
        if self.probes:
            out["probes"] = [{k: (list(v) if isinstance(v, tuple) else v)
                              for k, v in dataclasses.asdict(p).items()} for p in self.probes]
        return out

    def to_toml(self) -> str:
        return dumps_toml(self.to_dict())


def tables() -> list[tuple[str, type]]:
    """``(name, dataclass)`` of every table of a Config: the ``[section]`` tables, then
    ``("probes[]", ProbeConfig)`` for the ``[[probes]]`` entries."""
    return [(f.name, f.default_factory) for f in dataclasses.fields(Config)
            if f.name != "probes"] + [("probes[]", ProbeConfig)]


#: the keys ``--set`` may change when a run is resumed (``jsph run --resume``): the end time
#: and output-only options; the physics must stay that of the checkpoint.
RESUME_KEYS = ("time.t_end",) + tuple(f"output.{f.name}" for f in dataclasses.fields(OutputConfig))


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_fmt(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {v!r} to TOML")


def dumps_toml(data: dict) -> str:
    """Minimal TOML writer for the resolved config (sections of scalars/lists; None omitted)."""
    lines = []
    for section, values in data.items():
        for table in (values if isinstance(values, list) else [values]):
            lines.append(f"[[{section}]]" if isinstance(values, list) else f"[{section}]")
            for k, v in table.items():
                if v is not None:
                    lines.append(f"{k} = {_fmt(v)}")
            lines.append("")
    return "\n".join(lines)


def field_type(f: dataclasses.Field) -> str:
    """The value type of a config field: ``"float"``, ``"int"``, ``"str"``, ``"bool"``,
    ``"tuple"`` or ``"dict"`` (``X | None`` fields are optional X)."""
    return str(f.type).split(" |")[0].strip()


def _finite_float(value) -> float | None:
    """``float(value)`` for a finite int/float (not bool); None otherwise (also for ints
    too large for a float)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        value = float(value)
    except OverflowError:
        return None
    return value if math.isfinite(value) else None


def _show(value, limit: int = 60) -> str:
    """``repr(value)`` shortened to ``limit`` characters, for one-line messages."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _key(name: str) -> str:
    """A key as typed in TOML: bare if it is a plain identifier, else quoted (one line)."""
    return name if name.replace("_", "").isalnum() and name.isascii() else repr(name)


def _type_name(tp) -> str:
    return {"float": "a number", "int": "an integer", "str": "a string", "bool": "true/false",
            "tuple": "a list of numbers"}.get(tp, tp)


def _check_value(section: str, f: dataclasses.Field, value: Any):
    name = f"{section}.{f.name}"
    meta = f.metadata
    base = field_type(f)
    if value is None:
        if meta.get("optional"):
            return None
        raise ConfigError(f"{name}: a value is required")
    if base == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{name} = {_show(value)}: must be true or false")
        return value
    if base == "str":
        if not isinstance(value, str):
            raise ConfigError(f"{name} = {_show(value)}: must be a string, one of {meta['choices']}")
        if meta.get("choices") and value not in meta["choices"]:
            raise ConfigError(f"{name} = {_show(value)}: allowed values are {', '.join(meta['choices'])}")
        return value
    if meta.get("shape") == "boxes":
        return _check_boxes(name, value)
    if meta.get("shape") == "point":
        numbers = [_finite_float(x) for x in value] if isinstance(value, (list, tuple)) else []
        if len(numbers) != 2 or any(x is None for x in numbers):
            raise ConfigError(f"{name} = {_show(value)}: must be [x, y] (two finite numbers, m)")
        return tuple(numbers)
    if meta.get("shape") in ("bounds", "values"):
        return _check_table(name, value, meta["shape"])
    if meta.get("shape") == "names":
        return _check_names(name, value, meta["choices"])
    if meta.get("shape") == "times":
        numbers = [_finite_float(x) for x in value] if isinstance(value, (list, tuple)) else [None]
        if any(x is None or x <= 0 for x in numbers):
            raise ConfigError(f"{name} = {_show(value)}: must be a list of times > 0 s")
        return tuple(numbers)
    if base == "tuple":
        numbers = [_finite_float(x) for x in value] if isinstance(value, (list, tuple)) else [None]
        if any(x is None or x < 0 for x in numbers):
            raise ConfigError(f"{name} = {_show(value)}: must be a list of non-negative numbers")
        return tuple(numbers)
    if base == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name} = {_show(value)}: must be {_type_name('int')}")
    elif base == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{name} = {_show(value)}: must be {_type_name('float')}")
        number = _finite_float(value)
        if number is None:
            raise ConfigError(f"{name} = {_show(value)}: must be a finite number")
        value = number
    lo, hi = meta.get("lo"), meta.get("hi")
    bad = ((lo is not None and (value <= lo if meta.get("lo_open") else value < lo))
           or (hi is not None and (value >= hi if meta.get("hi_open") else value > hi)))
    if bad:
        left = "-inf" if lo is None else repr(lo)
        right = "inf" if hi is None else repr(hi)
        brackets = ("(" if meta.get("lo_open") or lo is None else "[",
                    ")" if meta.get("hi_open") or hi is None else "]")
        raise ConfigError(f"{name} = {_show(value)}: must be in {brackets[0]}{left}, {right}{brackets[1]}")
    return value


def _check_boxes(name: str, value):
    """A list of boxes ``[x_min, x_max, y_min, y_max]`` (m) with min < max."""
    if not isinstance(value, (list, tuple)):
        raise ConfigError(f"{name} = {_show(value)}: must be a list of [x_min, x_max, y_min, y_max] boxes")
    boxes = []
    for k, box in enumerate(value):
        if (not isinstance(box, (list, tuple)) or len(box) != 4
                or any(_finite_float(x) is None for x in box)):
            raise ConfigError(f"{name}[{k}] = {_show(box)}: must be [x_min, x_max, y_min, y_max] "
                              "(four finite numbers, m)")
        if not (box[0] < box[1] and box[2] < box[3]):
            raise ConfigError(f"{name}[{k}] = {list(box)!r}: needs x_min < x_max and y_min < y_max")
        boxes.append(tuple(float(x) for x in box))
    return tuple(boxes)


def _check_table(name: str, value, shape: str) -> dict:
    """``{param = [lo, hi]}`` (``bounds``, lo < hi) or ``{param = value}`` (``values``), the
    names from :data:`PARAM_KEYS`."""
    form = "{name = [lo, hi], ...}" if shape == "bounds" else "{name = value, ...}"
    if not isinstance(value, dict):
        raise ConfigError(f"{name} = {_show(value)}: must be an inline table {form}")
    out = {}
    for key, item in value.items():
        where = f"{name}.{_key(key)}"
        if key not in PARAM_KEYS:
            raise ConfigError(f"{where}: not a parameter that can be fitted; allowed: "
                              f"{', '.join(sorted(PARAM_KEYS))}")
        if shape == "values":
            number = _finite_float(item)
            if number is None:
                raise ConfigError(f"{where} = {_show(item)}: must be a finite number")
            out[key] = number
            continue
        pair = [_finite_float(x) for x in item] if isinstance(item, (list, tuple)) else []
        if len(pair) != 2 or None in pair:
            raise ConfigError(f"{where} = {_show(item)}: must be [lo, hi] (two finite numbers)")
        if not pair[0] < pair[1]:
            raise ConfigError(f"{where} = {_show(item)}: needs lo < hi")
        out[key] = tuple(pair)
    return out


def _check_names(name: str, value, choices) -> tuple:
    """A non-empty list of distinct observable names (``probe:NAME`` for a probe)."""
    allowed = ", ".join(choices) + ", probe:NAME"
    if not isinstance(value, (list, tuple)) or not value:
        raise ConfigError(f"{name} = {_show(value)}: must be a non-empty list of names ({allowed})")
    for item in value:
        if not isinstance(item, str) or not (item in choices or (
                item.startswith("probe:") and len(item) > 6)):
            raise ConfigError(f"{name}: {_show(item)} is not an observable; allowed: {allowed}")
    if len(set(value)) != len(value):
        raise ConfigError(f"{name} = {_show(value)}: names must not repeat")
    return tuple(value)


def from_dict(data: dict) -> Config:
    """Validate a nested dict (as read from TOML) into a :class:`Config`."""
    if not isinstance(data, dict):
        raise ConfigError("config: must be a table of sections")
    sections = {f.name: f for f in dataclasses.fields(Config) if f.name != "probes"}
    built = {}
    for key in data:
        if key not in sections and key != "probes":
            raise ConfigError(f"{_key(key)}: unknown section; allowed: "
                              f"{', '.join(sections)}, [[probes]]")
    built["probes"] = _check_probes(data.get("probes", []))
    for sec_name, sec_field in sections.items():
        cls = sec_field.default_factory
        values = data.get(sec_name, {})
        if not isinstance(values, dict):
            raise ConfigError(f"{sec_name}: must be a table, got {_show(values)}")
        allowed = {f.name: f for f in dataclasses.fields(cls)}
        for key in values:
            if key not in allowed:
                raise ConfigError(f"{sec_name}.{_key(key)}: unknown key; allowed: {', '.join(allowed)}")
        kwargs = {}
        for name, f in allowed.items():
            if name in values:
                kwargs[name] = _check_value(sec_name, f, values[name])
        built[sec_name] = cls(**kwargs)
    config = Config(**built)
    _check_consistency(config)
    return config


def _check_probes(entries) -> tuple:
    """``[[probes]]``: a list of tables, each with the keys of :class:`ProbeConfig`."""
    if isinstance(entries, dict) or not isinstance(entries, list):
        raise ConfigError("probes: must be an array of tables, [[probes]] (one per probe)")
    allowed = {f.name: f for f in dataclasses.fields(ProbeConfig)}
    probes, names = [], set()
    for k, entry in enumerate(entries):
        where = f"probes[{k}]"
        if not isinstance(entry, dict):
            raise ConfigError(f"{where}: must be a table with keys {', '.join(allowed)}")
        for key in entry:
            if key not in allowed:
                raise ConfigError(f"{where}.{_key(key)}: unknown key; allowed: {', '.join(allowed)}")
        kwargs = {name: _check_value(where, f, entry.get(name)) for name, f in allowed.items()}
        name = kwargs["name"]
        if not name or not set(name) <= PROBE_NAME_CHARS or name == "t":
            raise ConfigError(f"{where}.name = {_show(name)}: must be letters, digits, _ . - "
                              "(not 't', the time column)")
        if name in names:
            raise ConfigError(f"{where}.name = {_show(name)}: another probe has this name")
        names.add(name)
        probes.append(ProbeConfig(**kwargs))
    return tuple(probes)


def _check_probe_places(config: Config):
    """Every probe lies inside the tank (on its wall planes at most), its face too."""
    s = config.scene
    top = s.wall_height
    for k, p in enumerate(config.probes):
        x, y = p.position
        size = p.size if p.size is not None else s.dx
        where = f"probes[{k}] ({p.name})"
        tol = 1e-9
        if not (-tol <= x <= s.tank_width + tol and -tol <= y <= top + tol):
            raise ConfigError(f"{where}.position = {[x, y]!r}: outside the tank [0, "
                              f"{s.tank_width!r}] x [0, {top!r}] m (inside a wall or beyond it)")
        if p.kind == "pressure":
            on_bed = abs(y) <= tol
            centre, length = (x, s.tank_width) if on_bed else (y, top)
            if centre - size / 2 < -tol or centre + size / 2 > length + tol:
                raise ConfigError(f"{where}: its face ({'x' if on_bed else 'y'} from "
                                  f"{centre - size / 2:.4g} to {centre + size / 2:.4g} m, size "
                                  f"{size!r}) reaches outside the tank")


#: how far (in cells) a scene length may sit from a whole number of dx: round-off only
LATTICE_TOL = 1e-6


def _lattice_lengths(scene) -> tuple:
    """The scene lengths the particle lattice must fill exactly (the column's width only
    matters for a dam break; a tank at rest fills the tank)."""
    names = ("column_height", "tank_width", "wall_height")
    return ("column_width",) + names if scene.kind == "dam_break" else names


def _nice(length: float) -> str:
    return f"{length:.10g}"


def _check_consistency(config: Config):
    s, p, sv = config.scene, config.physics, config.solver
    if s.column_width > s.tank_width:
        raise ConfigError(f"scene.column_width = {s.column_width!r}: must not exceed "
                          f"scene.tank_width = {s.tank_width!r}")
    if s.column_height > s.wall_height:
        raise ConfigError(f"scene.column_height = {s.column_height!r}: must not exceed "
                          f"scene.wall_height = {s.wall_height!r}")
    for name in _lattice_lengths(s):
        cells = getattr(s, name) / s.dx
        whole = round(cells)
        if abs(cells - whole) > LATTICE_TOL:
            lo, hi = math.floor(cells), math.ceil(cells)
            raise ConfigError(f"scene.{name} = {getattr(s, name)!r}: not a whole number of "
                              f"scene.dx = {s.dx!r} ({cells:.6g} cells); the particles fill whole "
                              f"cells, so the scene would not be the one asked for: use "
                              f"{_nice(lo * s.dx)} or {_nice(hi * s.dx)}")
        if cells < 2:
            raise ConfigError(f"scene.{name} = {getattr(s, name)!r}: must be at least 2 dx "
                              f"(dx = {s.dx!r})")
        if cells > 4000:
            raise ConfigError(f"scene.{name} = {getattr(s, name)!r}: more than 4000 dx "
                              f"(dx = {s.dx!r}); refine less")
    if sv.kappa_max is not None and sv.kappa_max < p.kappa:
        raise ConfigError(f"solver.kappa_max = {sv.kappa_max!r}: must be >= physics.kappa = {p.kappa!r}")
    if s.wall_layers * s.dx < 2 * (sv.kappa_max or p.kappa) * s.dx - 1e-12:
        raise ConfigError(f"scene.wall_layers = {s.wall_layers!r}: must cover the kernel support "
                          f"2 kappa = {2 * (sv.kappa_max or p.kappa):.3g} (in dx)")
    _check_sediment(config)
    _check_probe_places(config)
    _check_calibration(config)
    if config.time.frame_interval > config.time.t_end:
        raise ConfigError(f"time.frame_interval = {config.time.frame_interval!r}: must not exceed "
                          f"time.t_end = {config.time.t_end!r}")


def _value_at(config: Config, key: str):
    section, name = key.split(".")
    return getattr(getattr(config, section), name)


def _check_param_value(config: Config, key: str, value):
    """``value`` checked against the range of the config key ``section.name``."""
    section, name = key.split(".")
    spec = {f.name: f for f in dataclasses.fields(type(getattr(config, section)))}[name]
    _check_value(section, spec, value)


def _check_calibration(config: Config):
    """``[calibrate]``: start values inside their bounds, ``true`` values allowed for their
    keys, kappa within the list's ``kappa_max``, probes that exist, times within reach."""
    cal = config.calibrate
    kappa_max = config.solver.kappa_max or config.physics.kappa
    for name, (lo, hi) in cal.bounds.items():
        key = PARAM_KEYS[name]
        start = _value_at(config, key)
        if start is not None and not lo < start < hi:
            raise ConfigError(f"calibrate.bounds.{name} = {[lo, hi]!r}: the start value {key} = "
                              f"{start!r} must lie strictly inside")
        for end in (lo, hi):
            try:
                _check_param_value(config, key, end)
            except ConfigError as err:
                raise ConfigError(f"calibrate.bounds.{name} = {[lo, hi]!r}: {err}") from None
        if name == "kappa" and hi > kappa_max + 1e-12:
            raise ConfigError(f"calibrate.bounds.kappa = {[lo, hi]!r}: the upper bound exceeds "
                              f"solver.kappa_max = {kappa_max!r} (set solver.kappa_max >= {hi!r})")
    for name, value in cal.true.items():
        try:
            _check_param_value(config, PARAM_KEYS[name], value)
        except ConfigError as err:
            raise ConfigError(f"calibrate.true.{name} = {value!r}: {err}") from None
        if name == "kappa" and value > kappa_max + 1e-12:
            raise ConfigError(f"calibrate.true.kappa = {value!r}: exceeds solver.kappa_max = "
                              f"{kappa_max!r}")
    names = {p.name for p in config.probes}
    for item in cal.observables:
        if item.startswith("probe:") and item[6:] not in names:
            raise ConfigError(f"calibrate.observables: {item!r} names no [[probes]] entry; "
                              f"probes: {', '.join(sorted(names)) or 'none'}")


def require_calibration(config: Config):
    """Raise ConfigError unless ``[calibrate]`` says what to fit (and, for a synthetic
    target, the true parameters): the checks ``jsph calibrate`` adds to a valid config."""
    cal = config.calibrate
    if not cal.bounds:
        raise ConfigError("calibrate.bounds: empty; name the parameters to fit, e.g. "
                          "bounds = {c = [1.0, 5.0]} (see configs/calibrate_c.toml)")
    if cal.target == "synthetic" and not cal.true:
        raise ConfigError("calibrate.true: a synthetic target needs its parameters, e.g. "
                          "true = {c = 2.65}")
    if cal.target == "synthetic" and not cal.times:
        raise ConfigError("calibrate.times: a synthetic target needs its observation times, "
                          "e.g. times = [0.05, 0.1, 0.15, 0.2]")
    if cal.target == "synthetic" and max(cal.times) > config.time.t_end:
        raise ConfigError(f"calibrate.times: {max(cal.times)!r} s is after time.t_end = "
                          f"{config.time.t_end!r} s")
    if cal.target == "martin_moyce":
        s = config.scene
        if cal.observables != ("front",):
            raise ConfigError(f"calibrate.observables = {list(cal.observables)!r}: the "
                              "martin_moyce target observes the front only; use [\"front\"]")
        if s.kind != "dam_break" or abs(s.column_height / s.column_width - 2.0) > 0.05:
            raise ConfigError("calibrate.target = \"martin_moyce\": needs a dam break with a "
                              "column twice as high as wide (scene.column_height = 2 "
                              "scene.column_width), the experiment's geometry")
    if "beta" in cal.bounds and config.solver.free_surface != "soft":
        raise ConfigError("calibrate.bounds.beta: beta has no gradient with the hard "
                          "free-surface threshold; set solver.free_surface = \"soft\"")
    sed = config.sediment
    sediment = [o for o in cal.observables if o.startswith("sediment")]
    if sediment and not (sed.boxes or sed.bottom_layer > 0 or sed.random_fraction > 0):
        raise ConfigError(f"calibrate.observables: {sediment[0]!r} needs sediment in the scene "
                          "(the [sediment] section makes none)")


def _check_sediment(config: Config):
    """Sediment regions must lie inside the water and contain at least one particle."""
    s, sed = config.scene, config.sediment
    width = s.tank_width if s.kind == "hydrostatic" else s.column_width
    if sed.bottom_layer > s.column_height:
        raise ConfigError(f"sediment.bottom_layer = {sed.bottom_layer!r}: must not exceed "
                          f"scene.column_height = {s.column_height!r}")
    if 0 < sed.bottom_layer < s.dx:
        raise ConfigError(f"sediment.bottom_layer = {sed.bottom_layer!r}: thinner than one "
                          f"particle (scene.dx = {s.dx!r}); use 0 for none")
    tol = 1e-9
    for k, (x0, x1, y0, y1) in enumerate(sed.boxes):
        if x0 < -tol or y0 < -tol or x1 > width + tol or y1 > s.column_height + tol:
            raise ConfigError(f"sediment.boxes[{k}] = {[x0, x1, y0, y1]!r}: must lie inside the "
                              f"water [0, {width!r}] x [0, {s.column_height!r}] m")
        nx = math.floor(x1 / s.dx - 0.5 + tol) - math.ceil(x0 / s.dx - 0.5 - tol) + 1
        ny = math.floor(y1 / s.dx - 0.5 + tol) - math.ceil(y0 / s.dx - 0.5 - tol) + 1
        if nx < 1 or ny < 1:
            raise ConfigError(f"sediment.boxes[{k}] = {[x0, x1, y0, y1]!r}: contains no particle "
                              f"centre at scene.dx = {s.dx!r}")


def parse_override(text: str) -> tuple[str, str, Any]:
    """Parse ``section.key=value`` (value in TOML syntax; bare words are strings)."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected section.key=value")
    key, raw = text.split("=", 1)
    key, raw = key.strip(), raw.strip()
    parts = key.split(".")
    if len(parts) != 2 or not all(parts):
        raise ConfigError(f"--set {text!r}: the key must be section.key, e.g. physics.beta")
    if raw == "":
        raise ConfigError(f"--set {text!r}: missing value")
    try:
        parsed = tomllib.loads(f"v = {raw}")
    except ValueError:  # TOMLDecodeError, or an integer over Python's digit limit
        if raw.replace("_", "").isalnum():
            return parts[0], parts[1], raw
        raise ConfigError(f"--set {text!r}: the value is not valid TOML") from None
    if list(parsed) != ["v"]:
        raise ConfigError(f"--set {text!r}: the value must be a single TOML value")
    return parts[0], parts[1], parsed["v"]


def apply_overrides(data: dict, overrides) -> dict:
    data = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
    for text in overrides or ():
        section, key, value = parse_override(text)
        if section == "probes":
            raise ConfigError(f"--set {text!r}: probes are [[probes]] tables; edit them in the "
                              "config file")
        target = data.setdefault(section, {})
        if not isinstance(target, dict):
            raise ConfigError(f"{_key(section)}: must be a table")
        target[key] = value
    return data


def check_resume_overrides(overrides):
    """Raise :class:`ConfigError` for an override a resumed run cannot take (see RESUME_KEYS)."""
    for text in overrides or ():
        section, key, _ = parse_override(text)
        if f"{section}.{key}" not in RESUME_KEYS:
            raise ConfigError(f"--set {text!r}: {_key(section)}.{_key(key)} cannot change on --resume "
                              f"(the run must continue with the physics of its checkpoint); "
                              f"allowed: {', '.join(RESUME_KEYS)}")


def _parse_toml(text: str, where: str) -> dict:
    try:
        return tomllib.loads(text)
    except ValueError as err:  # TOMLDecodeError, or an integer over Python's digit limit
        raise ConfigError(f"{where}: malformed TOML ({err})") from None


#: named accuracy presets: each a list of ``--set`` overrides applied before the user's own
#: (``jsph run CONFIG --preset NAME``, ``load(path, preset=NAME)``). Chosen from the chart of
#: ``benchmarks/speed_accuracy.py``, where each is a point of its own; what each costs and
#: delivers is in the README (block ``speed-accuracy``) and docs/performance.md.
PRESETS = {
    "fast": ("time.courant=0.4",),
}


def preset_overrides(name: str | None) -> tuple:
    """The ``--set`` overrides of preset ``name`` (None: none); :class:`ConfigError` naming
    the presets if there is no such preset."""
    if name is None:
        return ()
    if name not in PRESETS:
        raise ConfigError(f"preset {name!r}: no such preset; allowed: "
                          + ", ".join(f"{k!r}" for k in PRESETS))
    return PRESETS[name]


def load(path, overrides=(), preset: str | None = None) -> Config:
    """Read and validate a TOML config file, applying the overrides of ``preset``
    (:data:`PRESETS`), then ``--set`` overrides (so a ``--set`` of the same key wins)."""
    path = Path(path)
    where = f"config file {str(path)!r}"
    if path.is_dir():
        raise ConfigError(f"{where}: is a directory, not a TOML file")
    if not path.is_file():
        raise ConfigError(f"{where}: not found")
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise ConfigError(f"{where}: not UTF-8 text") from None
    except OSError as err:
        raise ConfigError(f"{where}: cannot be read ({err.strerror})") from None
    return from_dict(apply_overrides(_parse_toml(text, where),
                                     (*preset_overrides(preset), *(overrides or ()))))


def loads(text: str, overrides=(), preset: str | None = None) -> Config:
    """Validate TOML text, applying a preset's and ``--set`` overrides (see :func:`load`)."""
    return from_dict(apply_overrides(_parse_toml(text, "config"),
                                     (*preset_overrides(preset), *(overrides or ()))))


def at_spacing(config: Config, dx: float) -> Config:
    """The scene of ``config`` at particle spacing ``dx``, for resolution studies: every
    length the lattice fills (the column's width and height, the tank's width, the walls'
    height) is rounded to the nearest whole number of ``dx`` (half to even), and a probe on
    the right wall stays on it. A config that sets ``scene.dx`` itself must give whole cells
    (:func:`load` refuses it otherwise); this is the explicit, named rounding. The returned
    config holds the lengths the scene is built with."""
    data = config.to_dict()
    data["scene"]["dx"] = dx
    old_width = config.scene.tank_width
    for name in _lattice_lengths(config.scene):
        data["scene"][name] = round(getattr(config.scene, name) / dx) * dx
    for probe in data.get("probes", []):
        if abs(probe["position"][0] - old_width) <= 1e-12 * max(1.0, old_width):
            probe["position"][0] = data["scene"]["tank_width"]
    return from_dict(data)


def _allowed_text(f: dataclasses.Field) -> str:
    """The "allowed" column of :func:`reference_markdown` for one field."""

    def number(value) -> str:
        return "inf" if value is None else f"{value:g}"

    meta, base = f.metadata, field_type(f)
    params = ", ".join(f"`{k}`" for k in sorted(PARAM_KEYS))
    if meta.get("shape") == "names":
        text = ("list of " + ", ".join(f'`"{c}"`' for c in meta["choices"])
                + ', `"probe:NAME"`')
    elif meta.get("shape") == "bounds":
        text = f"`{{name = [lo, hi]}}`, lo < hi, names from {params}"
    elif meta.get("shape") == "values":
        text = f"`{{name = value}}`, names from {params}"
    elif meta.get("shape") == "times":
        text = "list of times > 0, at most `time.t_end`"
    elif meta.get("choices"):
        text = ", ".join(f'`"{c}"`' for c in meta["choices"])
    elif base == "bool":
        text = "`true`, `false`"
    elif meta.get("shape") == "boxes":
        text = "list of `[x_min, x_max, y_min, y_max]`, min < max, inside the water"
    elif meta.get("shape") == "point":
        text = "`[x, y]` inside the tank"
    elif base == "str":
        text = "a unique name"
    elif base == "tuple":
        text = "list of numbers >= 0"
    else:
        lo, hi = meta.get("lo"), meta.get("hi")
        left = "(" if lo is None or meta.get("lo_open") else "["
        right = ")" if hi is None or meta.get("hi_open") else "]"
        kind = "integer" if base == "int" else "number"
        text = f"{kind} in {left}{'-inf' if lo is None else number(lo)}, {number(hi)}{right}"
    return text + (", or unset" if meta.get("optional") else "")


def reference_markdown() -> str:
    """The configuration reference as Markdown, generated from the fields above.

    One table row per key (``section.key``): type, default (TOML syntax; "auto" where the
    scene computes it), allowed values and meaning with the unit (from each field's doc),
    then the rules that tie keys together (:func:`_check_consistency`). README.md carries
    it between ``<!-- config:start -->`` and ``<!-- config:end -->``
    (``python benchmarks/write_reference.py``), so the reference cannot drift from the code.
    """
    import re

    units = r"units of dx|kg/m\^3|m\^2/s|m/s\^2|m/s|m|s"
    pattern = re.compile(rf"^(?P<text>.*), (?P<unit>{units})(?P<thick> thick)?(?P<note> \(.*\))?$")

    def meaning(doc: str) -> tuple[str, str]:
        match = pattern.match(doc)
        if match is None:
            return doc, "-"
        text = match["text"] + (" (thickness)" if match["thick"] else "") + (match["note"] or "")
        unit = "dx" if match["unit"] == "units of dx" else match["unit"]
        return text, unit

    def default(f: dataclasses.Field) -> str:
        value = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if value is None:
            return "auto" if f.metadata.get("optional") else "required"
        return f"`{_fmt(list(value) if isinstance(value, tuple) else value)}`"

    lines = ["| key | type | default | allowed | meaning | unit |",
             "|---|---|---|---|---|---|"]
    for section, cls in tables():
        for f in dataclasses.fields(cls):
            text, unit = meaning(f.metadata.get("doc", ""))
            kind = {"float": "number", "int": "integer", "str": "string", "bool": "bool",
                    "tuple": "list", "dict": "table"}[field_type(f)]
            text = text.replace("|", "\\|")
            lines.append(f"| `{section}.{f.name}` | {kind} | {default(f)} | {_allowed_text(f)} "
                         f"| {text} | {unit} |")
    lines += [
        "",
        "Rules between keys (checked when a config is loaded, each an error naming the key):",
        "`scene.column_width` <= `scene.tank_width` and `scene.column_height` <= "
        "`scene.wall_height`; every length of the scene (the column's width for a dam break, "
        "its height, the tank's width, the walls' height) is a whole number of `scene.dx` "
        "(the particles fill whole cells) and spans at least 2 and at most 4000 of them; `solver.kappa_max` >= `physics.kappa`; `scene.wall_layers` covers the "
        "kernel support (`wall_layers` >= 2 `kappa_max`); `sediment.bottom_layer` is 0 or at "
        "least one `scene.dx` and at most `scene.column_height`; every sediment box lies inside "
        "the water and contains a particle centre; `time.frame_interval` <= `time.t_end`; every "
        "probe (`[[probes]]`, one table each, names unique) and its sensor face lie inside the "
        "tank; a calibrated parameter's start value lies strictly inside its "
        "`calibrate.bounds`, and the bounds and `calibrate.true` are allowed values of the "
        "parameter's own key (kappa at most `solver.kappa_max`); a `probe:NAME` observable names "
        "a `[[probes]]` entry. `jsph calibrate` also needs `calibrate.bounds`, and for a "
        "synthetic target `calibrate.true` and `calibrate.times` (ending by `time.t_end`); "
        "fitting `beta` needs `solver.free_surface = \"soft\"`; the martin_moyce target "
        "observes the front of a column twice as high as wide. "
        "On `jsph run --resume` only " + ", ".join(f"`{k}`" for k in RESUME_KEYS)
        + " may change.",
    ]
    return "\n".join(lines) + "\n"
