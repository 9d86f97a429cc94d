"""The :class:`Conditions` object: actuators, transport delays, sensors and the controller's
model error of a run, with the packaged presets (``ideal``, ``realistic``, ``wiese2015``;
docs/conditions.md).

Conditions are plain data (a frozen dataclass of frozen sections) that load from TOML,
round-trip through :meth:`Conditions.as_dict` / :meth:`Conditions.from_dict` (JSON-able)
and are turned into the compiled loop's tables by :meth:`Conditions.actuator_table`,
:meth:`Conditions.delay_steps` and :meth:`Conditions.sensor_table`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, Literal, Mapping, overload

import numpy as np

from hyperftc.errors import ConfigError
from hyperftc.vehicle.parameters import STATE_NAMES, VehicleParameters

ELASTIC_STATES = ("eta1", "eta1_dot", "eta2", "eta2_dot", "eta3", "eta3_dot")
CHANNELS = ("phi", "elevator")
#: Longest transport delay per channel, s, and longest delay line, plant steps.
MAX_DELAY_S = 10.0
MAX_DELAY_STEPS = 100_000


@overload
def _number(section: str, name: str, v, minimum: float | None = ..., allow_none: Literal[False] = ...,
            positive: bool = ...) -> float: ...
@overload
def _number(section: str, name: str, v, minimum: float | None = ..., allow_none: bool = ...,
            positive: bool = ...) -> float | None: ...
def _number(section: str, name: str, v, minimum: float | None = 0.0, allow_none: bool = False,
            positive: bool = False) -> float | None:
    if v is None and allow_none:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
            or not math.isfinite(v):
        raise ConfigError(f"conditions {section}.{name} must be a finite number, got {v!r}")
    v = float(v)
    if positive and v <= 0.0:
        raise ConfigError(f"conditions {section}.{name} must be positive, got {v:g}")
    if minimum is not None and v < minimum:
        raise ConfigError(f"conditions {section}.{name} must be >= {minimum:g}, got {v:g}")
    return v


def _check_numbers(obj, section: str, spec: Mapping[str, dict]) -> None:
    for name, kw in spec.items():
        object.__setattr__(obj, name, _number(section, name, getattr(obj, name), **kw))


@dataclasses.dataclass(frozen=True)
class Actuators:
    """Actuator dynamics and limits (0 = none; limits None = the vehicle's).

    A channel is instantaneous (today's default), a first-order lag (``*_time_constant``)
    or second-order (``*_wn`` rad/s with damping ``*_zeta``), discretised exactly over the
    plant step; the rate limit then acts on the position.
    """

    elevator_wn: float = 0.0  # rad/s
    elevator_zeta: float = 0.7
    elevator_time_constant: float = 0.0  # s
    elevator_rate_limit_dps: float = 0.0  # deg/s
    elevator_min_deg: float | None = None
    elevator_max_deg: float | None = None
    phi_wn: float = 0.0
    phi_zeta: float = 0.7
    phi_time_constant: float = 0.0  # s (fuel valve)
    phi_rate_limit: float = 0.0  # 1/s
    phi_min: float | None = None
    phi_max: float | None = None

    def __post_init__(self):
        _check_numbers(self, "actuators", {
            "elevator_wn": {}, "elevator_zeta": {"positive": True}, "elevator_time_constant": {},
            "elevator_rate_limit_dps": {}, "elevator_min_deg": {"minimum": None, "allow_none": True},
            "elevator_max_deg": {"minimum": None, "allow_none": True}, "phi_wn": {},
            "phi_zeta": {"positive": True}, "phi_time_constant": {}, "phi_rate_limit": {},
            "phi_min": {"minimum": None, "allow_none": True},
            "phi_max": {"minimum": None, "allow_none": True}})
        for c in CHANNELS:
            if getattr(self, f"{c}_wn") > 0 and getattr(self, f"{c}_time_constant") > 0:
                raise ConfigError(f"conditions actuators: {c} is either first-order "
                                  f"({c}_time_constant) or second-order ({c}_wn), not both")

    def limits(self, params: VehicleParameters) -> tuple[tuple[float, float], tuple[float, float]]:
        """Position limits (phi, elevator in rad): these, or the vehicle's where None."""
        phi = (params.phi_min if self.phi_min is None else self.phi_min,
               params.phi_max if self.phi_max is None else self.phi_max)
        lo = params.delta_e_min_deg if self.elevator_min_deg is None else self.elevator_min_deg
        hi = params.delta_e_max_deg if self.elevator_max_deg is None else self.elevator_max_deg
        if not (phi[0] < phi[1] and lo < hi):
            raise ConfigError("conditions actuators: each minimum position must be below its maximum")
        return phi, (math.radians(lo), math.radians(hi))


@dataclasses.dataclass(frozen=True)
class Delay:
    """Pure transport delay of each control channel, s (a multiple of the plant step)."""

    phi: float = 0.0
    elevator: float = 0.0

    def __post_init__(self):
        _check_numbers(self, "delay", {"phi": {}, "elevator": {}})
        for c in CHANNELS:
            if getattr(self, c) > MAX_DELAY_S:
                raise ConfigError(f"conditions delay.{c} = {getattr(self, c):g} s is longer than "
                                  f"{MAX_DELAY_S:g} s (the longest delay line)")


@dataclasses.dataclass(frozen=True)
class Sensors:
    """Measurement: white noise (standard deviation) and bias per state in the state's units,
    a first-order lag on every measured state (s, 0 = none), whether the elastic states
    are measured (if not the controller sees their trim values), the noise seed."""

    noise: Mapping[str, float] = dataclasses.field(default_factory=dict)
    bias: Mapping[str, float] = dataclasses.field(default_factory=dict)
    time_constant: float = 0.0
    elastic_measured: bool = True
    seed: int | None = None

    def __post_init__(self):
        for field in ("noise", "bias"):
            d = getattr(self, field)
            if not isinstance(d, Mapping):
                raise ConfigError(f"conditions sensors.{field} must be a table STATE = value")
            out = {}
            for k, v in d.items():
                if k not in STATE_NAMES:
                    raise ConfigError(f"conditions sensors.{field}: unknown state {k!r}; states are "
                                      f"{', '.join(STATE_NAMES)}")
                out[k] = _number(f"sensors.{field}", k, v, minimum=0.0 if field == "noise" else None)
            object.__setattr__(self, field, out)
        _check_numbers(self, "sensors", {"time_constant": {}})
        if not isinstance(self.elastic_measured, bool):
            raise ConfigError(f"conditions sensors.elastic_measured must be true or false, "
                              f"got {self.elastic_measured!r}")
        if self.seed is not None and (isinstance(self.seed, bool) or not isinstance(self.seed, int)
                                      or self.seed < 0):
            raise ConfigError(f"conditions sensors.seed must be a non-negative integer, got {self.seed!r}")


@dataclasses.dataclass(frozen=True)
class InputGain:
    """Gain on the effectiveness the plant sees per channel (1 = nominal; margins probing)."""

    phi: float = 1.0
    elevator: float = 1.0

    def __post_init__(self):
        _check_numbers(self, "input_gain", {"phi": {}, "elevator": {}})


_OPEN_TABLES = (["sensors", "noise"], ["sensors", "bias"], ["model_errors"])  # take new keys
_SECTIONS = {"actuators": Actuators, "delay": Delay, "sensors": Sensors, "input_gain": InputGain}


@dataclasses.dataclass(frozen=True)
class Conditions:
    """The flight conditions of a run (docs/conditions.md); ``Conditions()`` is ``ideal``.

    ``model_errors`` are relative errors of the controller's model on named vehicle
    parameters: the controller's coefficient is ``(1 + e)`` times the plant's, so
    ``{"CD_0": 0.05}`` makes the magnitude of C_D^0 5 % larger whatever its sign.
    """

    name: str = "ideal"
    description: str = ""
    actuators: Actuators = dataclasses.field(default_factory=Actuators)
    delay: Delay = dataclasses.field(default_factory=Delay)
    sensors: Sensors = dataclasses.field(default_factory=Sensors)
    model_errors: Mapping[str, float] = dataclasses.field(default_factory=dict)
    input_gain: InputGain = dataclasses.field(default_factory=InputGain)

    def __post_init__(self):
        for name, cls in _SECTIONS.items():
            v = getattr(self, name)
            if isinstance(v, Mapping):
                object.__setattr__(self, name, _section(cls, name, v))
            elif not isinstance(v, cls):
                raise ConfigError(f"conditions {name} must be a table, got {v!r}")
        if not isinstance(self.model_errors, Mapping):
            raise ConfigError("conditions model_errors must be a table PARAMETER = relative error")
        names = set(VehicleParameters.names())
        errors = {}
        for k, v in self.model_errors.items():
            if k not in names:
                raise ConfigError(f"conditions model_errors: unknown vehicle parameter {k!r} "
                                  "(names as in hyperftc/data/vehicle.toml, e.g. CM_delta_e)")
            errors[k] = _number("model_errors", k, v, minimum=-1.0)
        object.__setattr__(self, "model_errors", errors)
        for field in ("name", "description"):
            v = getattr(self, field)
            if not isinstance(v, str) or len(v) > 10_000:
                raise ConfigError(f"conditions {field} must be a string (at most 10,000 "
                                  f"characters), got {type(v).__name__}")

    # --- presets and files ------------------------------------------------------------
    @staticmethod
    def names() -> tuple[str, ...]:
        """The packaged presets (hyperftc/data/conditions/*.toml)."""
        folder = resources.files("hyperftc.data").joinpath("conditions")
        return tuple(sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml")))

    @classmethod
    def preset(cls, name: str) -> "Conditions":
        """A packaged preset by name (``ideal``, ``realistic``...)."""
        if name not in cls.names():
            raise ConfigError(f"unknown conditions preset {name!r}; choose from {', '.join(cls.names())} "
                              "or give a TOML file")
        text = resources.files("hyperftc.data").joinpath("conditions", f"{name}.toml").read_text()
        return cls.from_toml_text(text, f"preset {name}", default_name=name)

    @classmethod
    def load(cls, name_or_path: "str | Path") -> "Conditions":
        """A packaged preset name, or a TOML file path (sections as in the presets); the
        file is read by :func:`hyperftc.fileio.read_toml` (every read, decode or parse
        error is one line naming it)."""
        from hyperftc.fileio import MAX_NAME_CHARS, one_line, read_toml

        if not isinstance(name_or_path, (str, Path)):
            raise ConfigError(f"conditions must be a preset name or a TOML file, got "
                              f"{one_line(repr(name_or_path), 60)}")
        text = str(name_or_path)
        if not text.strip() or "\x00" in text:
            raise ConfigError(f"conditions {one_line(repr(text), 60)} is neither a preset "
                              f"({', '.join(cls.names())}) nor a TOML file")
        if len(text) > 4096:
            raise ConfigError(f"conditions: a name of {len(text):,} characters is neither a preset "
                              f"({', '.join(cls.names())}) nor a file name")
        path = Path(text)
        try:
            exists, is_file = path.exists(), path.is_file()
        except OSError:  # a name the file system cannot hold
            exists = is_file = False
        if text in cls.names() and not is_file:
            return cls.preset(text)
        if not is_file:
            if exists:
                raise ConfigError(f"conditions {one_line(text, 80)} is not a regular file")
            if len(text) > MAX_NAME_CHARS:
                text = text[:40] + "..."
            raise ConfigError(f"conditions {one_line(repr(text), 80)} is neither a preset "
                              f"({', '.join(cls.names())}) nor a TOML file")
        doc = read_toml(path, "conditions file")
        return cls._from_doc(doc, str(path), default_name=path.stem)

    @classmethod
    def from_toml_text(cls, text: str, source: str = "conditions", default_name: str = "custom"):
        from hyperftc.fileio import parse_toml

        return cls._from_doc(parse_toml(text, source), source, default_name)

    @classmethod
    def _from_doc(cls, doc: dict, source: str, default_name: str):
        doc.setdefault("name", default_name)
        try:
            return cls.from_dict(doc)
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from None

    @classmethod
    def from_dict(cls, d: Mapping) -> "Conditions":
        """Inverse of :meth:`as_dict` (unknown keys are an error)."""
        if not isinstance(d, Mapping):
            raise ConfigError(f"conditions must be a table, got {d!r}")
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ConfigError(f"unknown conditions section(s): {', '.join(sorted(unknown))}; "
                              f"sections are {', '.join(f.name for f in dataclasses.fields(cls))}")
        return cls(**dict(d))

    def as_dict(self) -> dict:
        """Plain, JSON-able data (round trip: :meth:`from_dict`)."""
        return to_plain(dataclasses.asdict(self))

    # --- changes ----------------------------------------------------------------------
    def replace(self, **changes: Any) -> "Conditions":
        """A copy with fields changed; dotted names reach into sections and tables, e.g.
        ``c.replace(**{"actuators.elevator_wn": 30.0, "sensors.noise.Q": 1e-3})``."""
        d = self.as_dict()
        for key, value in changes.items():
            parts = str(key).split(".")
            node = d
            for i, part in enumerate(parts[:-1]):
                if not isinstance(node.get(part), dict):
                    raise ConfigError(f"conditions has no section {'.'.join(parts[:i + 1])!r} "
                                      f"(in {key!r})")
                node = node[part]
            leaf = parts[-1]
            if leaf not in node and parts[:-1] not in _OPEN_TABLES:
                raise ConfigError(f"conditions has no setting {key!r}")
            node[leaf] = value
        return Conditions.from_dict(d)

    def with_delay(self, seconds: float, channel: str = "both") -> "Conditions":
        """A copy with ``seconds`` of transport delay added on a channel (or both)."""
        seconds = _number("delay", channel, seconds)
        return self.replace(**{f"delay.{c}": getattr(self.delay, c) + seconds
                               for c in _channels(channel)})

    def with_input_gain(self, gain: float, channel: str = "both") -> "Conditions":
        """A copy whose plant sees ``gain`` times the channel's effectiveness (1 = nominal)."""
        gain = _number("input_gain", channel, gain)
        return self.replace(**{f"input_gain.{c}": getattr(self.input_gain, c) * gain
                               for c in _channels(channel)})

    def overrides_from(self, base: "Conditions") -> dict[str, Any]:
        """The dotted settings (for :meth:`replace` or ``--condition``) that turn ``base``
        into these conditions (the name and description aside)."""
        out: dict[str, Any] = {}

        def walk(a, b, prefix):
            for k in sorted(set(a) | set(b)):
                va, vb = a.get(k), b.get(k)
                if isinstance(va, dict) or isinstance(vb, dict):
                    walk(va or {}, vb or {}, f"{prefix}{k}.")
                elif va != vb:
                    out[f"{prefix}{k}"] = 0.0 if va is None and k in ("noise", "bias") else va

        mine, theirs = self.as_dict(), base.as_dict()
        for key in ("name", "description"):
            mine.pop(key)
            theirs.pop(key)
        walk(mine, theirs, "")
        return out

    # --- what the loop needs ----------------------------------------------------------
    @property
    def is_ideal(self) -> bool:
        """No actuator dynamics, delay, sensor effect, model error or gain change."""
        return dataclasses.replace(self, name="ideal", description="") == Conditions()

    @property
    def elevator_rate_limit_dps(self) -> float:
        return self.actuators.elevator_rate_limit_dps

    def controller_model(self, nominal):
        """The controller's model: ``nominal`` (a Vehicle) with :attr:`model_errors` applied."""
        if not self.model_errors:
            return nominal
        return nominal.scaled({k: 1.0 + e for k, e in self.model_errors.items()})

    def actuator_table(self, params: VehicleParameters, plant_step: float) -> np.ndarray:
        """The loop's actuator table for a plant step ``dt / n_sub``."""
        from hyperftc.faults.actuators import actuator_table

        a = self.actuators
        phi_lim, de_lim = a.limits(params)
        return actuator_table(phi_lim, de_lim, plant_step,
                              (a.phi_rate_limit, math.radians(a.elevator_rate_limit_dps)),
                              (a.phi_time_constant, a.elevator_time_constant),
                              (a.phi_wn, a.elevator_wn), (a.phi_zeta, a.elevator_zeta),
                              (self.input_gain.phi, self.input_gain.elevator))

    def delay_steps(self, plant_step: float) -> np.ndarray:
        """Each channel's delay in plant steps; a delay that is not a multiple is an error."""
        out = np.zeros(2, dtype=np.int64)
        for c, name in enumerate(CHANNELS):
            d = getattr(self.delay, name)
            n = d / plant_step
            if not math.isfinite(n) or n > MAX_DELAY_STEPS:
                raise ConfigError(f"delay.{name} = {d!r} s is more than {MAX_DELAY_STEPS:,} "
                                  f"plant steps of {plant_step!r} s")
            if abs(n - round(n)) > 1e-9 * max(1.0, n):
                lo, hi = math.floor(n) * plant_step, math.ceil(n) * plant_step
                raise ConfigError(f"delay.{name} = {d!r} s is not a multiple of the plant step "
                                  f"dt/n_sub = {plant_step!r} s (nearest {lo:.12g} or {hi:.12g} s)")
            out[c] = int(round(n))
        return out

    def sensor_table(self, dt: float, hold_state, names=STATE_NAMES) -> np.ndarray:
        """The loop's sensor table for the flight states ``names`` (default the flexible
        vehicle's); unmeasured states are held at ``hold_state`` (the trim)."""
        from hyperftc.faults.sensors import sensor_table

        bias = np.array([self.sensors.bias.get(n, 0.0) for n in names])
        measured = [self.sensors.elastic_measured or n not in ELASTIC_STATES for n in names]
        return sensor_table(bias, self.sensors.time_constant, dt, measured, np.asarray(hold_state, float))

    def noise_sigmas(self) -> dict[str, float]:
        """The nonzero white-noise standard deviations, in state order."""
        return {n: self.sensors.noise[n] for n in STATE_NAMES if self.sensors.noise.get(n, 0.0) > 0.0}


def _channels(channel: str) -> tuple[str, ...]:
    if channel == "both":
        return CHANNELS
    if channel not in CHANNELS:
        raise ConfigError(f"channel must be phi, elevator or both, got {channel!r}")
    return (channel,)


def _section(cls, name: str, d: Mapping):
    unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
    if unknown:
        raise ConfigError(f"unknown conditions setting(s) "
                          f"{', '.join(f'{name}.{u}' for u in sorted(unknown))}; "
                          f"{name} has {', '.join(f.name for f in dataclasses.fields(cls))}")
    return cls(**dict(d))


def to_plain(o):
    if isinstance(o, Mapping):
        return {str(k): to_plain(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [to_plain(v) for v in o]
    return o


@functools.lru_cache(maxsize=1)
def _ideal() -> Conditions:
    return Conditions()


def as_conditions(spec) -> Conditions:
    """A :class:`Conditions` from None (``ideal``), a preset name or TOML path, a dict
    (:meth:`Conditions.as_dict` form, or ``{"preset": NAME, "overrides": {KEY: VALUE}}``)
    or a Conditions."""
    if spec is None:
        return _ideal()
    if isinstance(spec, Conditions):
        return spec
    if isinstance(spec, (str, Path)):
        return Conditions.load(spec)
    if isinstance(spec, Mapping):
        if "preset" in spec:
            extra = set(spec) - {"preset", "overrides"}
            if extra:
                raise ConfigError(f"conditions with a preset take only 'overrides', "
                                  f"got {', '.join(sorted(extra))}")
            preset, over = spec["preset"], spec.get("overrides")
            if not isinstance(preset, str):
                raise ConfigError(f"conditions preset must be a preset name or a TOML file name, "
                                  f"got {type(preset).__name__}")
            if over is not None and not isinstance(over, Mapping):
                raise ConfigError(f"conditions overrides must be a table KEY = VALUE, got "
                                  f"{type(over).__name__}")
            over = dict(over or {})
            if any(not isinstance(k, str) for k in over):
                raise ConfigError("conditions overrides: every key must be a string")
            return Conditions.load(preset).replace(**over)
        return Conditions.from_dict(spec)
    raise ConfigError(f"conditions must be a preset name, a TOML file or a table, got {spec!r}")


def parse_override(item: str) -> tuple[str, Any]:
    """``KEY=VALUE`` (VALUE a TOML value: 30, 0.02, true, "text") for :meth:`Conditions.replace`."""
    key, sep, value = str(item).partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"a condition override is KEY=VALUE (e.g. delay.elevator=0.03), got {item!r}")
    try:
        v = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        v = value.strip()
    return key.strip(), v
