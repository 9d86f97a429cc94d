"""The :class:`Vehicle`: parameters plus the model's operations (forces, trim, linearisation)."""

from __future__ import annotations

import functools
import math
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from hyperftc.errors import StateError
from hyperftc.trig import ANGLE_LIMIT
from hyperftc.vehicle import dynamics, linear
from hyperftc.vehicle import trim as _trim
from hyperftc.vehicle.parameters import N_CONTROLS, N_STATES, STATE_NAMES, VehicleParameters, X


class Forces(NamedTuple):
    """Eq. (2) and eq. (6): thrust, drag, lift (lbf), pitching moment (lbf ft), N_1..N_3."""

    T: float
    D: float
    L: float
    M: float
    N1: float
    N2: float
    N3: float


class Vehicle:
    """The flexible hypersonic vehicle of the paper; ``Vehicle()`` has the paper's data.

    ``Vehicle("parker2007")`` (or :meth:`from_name`) is a packaged vehicle by name,
    ``Vehicle.from_toml(path)`` one from a data file.
    """

    def __init__(self, params: "VehicleParameters | str | None" = None):
        if isinstance(params, str):
            params = VehicleParameters.from_name(params)
        self.params = VehicleParameters.paper() if params is None else params
        self._packed = self.params.pack()
        self._packed.setflags(write=False)

    # construction ------------------------------------------------------------------
    @classmethod
    def from_toml(cls, path: str | Path) -> "Vehicle":
        """From a data file, or a packaged vehicle by name (``"parker2007"``)."""
        return cls(VehicleParameters.from_toml(path))

    @classmethod
    def from_name(cls, name: str) -> "Vehicle":
        """A packaged vehicle: ``"paper"`` or ``"parker2007"``."""
        return cls(VehicleParameters.from_name(name))

    def with_overrides(self, **overrides: float) -> "Vehicle":
        return Vehicle(self.params.replace(**overrides))

    def scaled(self, factors: dict[str, float]) -> "Vehicle":
        return Vehicle(self.params.scaled(factors))

    @property
    def packed(self) -> np.ndarray:
        """Parameters as the kernels' float array (read-only)."""
        return self._packed

    def __repr__(self) -> str:
        return f"Vehicle(m={self.params.m}, h0={self.params.h0}, CD_0={self.params.CD_0})"

    def __eq__(self, other) -> bool:
        return isinstance(other, Vehicle) and self.params == other.params

    def __hash__(self) -> int:
        return hash(self.params)

    # model evaluation ---------------------------------------------------------------
    def derivatives(self, state, control) -> np.ndarray:
        """State derivative, eqs. (1) and (5)."""
        x, u = self._check(state, control)
        return dynamics.derivatives(x, u, self._packed)

    def forces(self, state, control) -> Forces:
        """T, D, L, M and N_1..N_3, eqs. (2) and (6)."""
        x, u = self._check(state, control)
        return Forces(*(float(v) for v in dynamics.forces(x, u, self._packed)))

    def dynamic_pressure(self, velocity: float, altitude: float) -> float:
        return float(dynamics.dynamic_pressure(float(velocity), float(altitude), self._packed))

    def trim(self, velocity: float, altitude: float, flight_path_angle: float = 0.0,
             check_limits: bool = True, acceleration: float = 0.0,
             flight_path_rate: float = 0.0) -> _trim.TrimPoint:
        """Equilibrium at (V, h, gamma); see :func:`hyperftc.vehicle.trim.trim`."""
        return _trim.trim(self.params, velocity, altitude, flight_path_angle,
                          check_limits=check_limits, acceleration=acceleration,
                          flight_path_rate=flight_path_rate)

    # flying it: what the simulator's run path asks of every vehicle -------------------
    #: the layout the simulator flies (this vehicle's own state) and its plant element
    #: (None: the loop's default, :func:`~hyperftc.vehicle.dynamics.rk4_step`)
    flight_names = STATE_NAMES
    elastic = True
    plant = None

    def flight_trim(self, velocity: float, altitude: float,
                    flight_path_angle: float = 0.0) -> _trim.TrimPoint:
        """The trim the simulator starts from (:meth:`trim`)."""
        return self.trim(velocity, altitude, flight_path_angle)

    def linearize(self, trim: _trim.TrimPoint, method: str = "complex") -> linear.LinearModel:
        A, B = linear.jacobians(self._packed, trim.state, trim.control, method=method)
        return linear.LinearModel(A, B, trim)

    def _check(self, state, control):
        x = np.asarray(state, dtype=float)
        u = np.asarray(control, dtype=float)
        if x.shape != (N_STATES,):
            raise StateError(f"state must have shape ({N_STATES},), got {x.shape}")
        if u.shape != (N_CONTROLS,):
            raise StateError(f"control must have shape ({N_CONTROLS},), got {u.shape}")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
            raise StateError("state and control must be finite (NaN or inf given)")
        if x[0] <= 0.0:
            raise StateError(f"velocity must be positive, got {x[0]} ft/s")
        for name, angle in (("angle of attack", x[X.theta] - x[X.gamma]),
                            ("flight-path angle", x[X.gamma])):
            if abs(angle) > ANGLE_LIMIT:
                raise StateError(f"{name} {math.degrees(angle):.1f} deg is outside the model's "
                                 f"domain of +/-{math.degrees(ANGLE_LIMIT):g} deg")
        return x, u


def require_flexible(vehicle, what: str) -> None:
    """One line (ConfigError) when ``vehicle`` is not the flexible vehicle's layout, for the
    analyses written on it (``what``: the linear margins, the dynamic ceiling...)."""
    if not isinstance(vehicle, Vehicle):
        from hyperftc.errors import ConfigError

        name = describe(vehicle.params)[0] if hasattr(vehicle, "params") else type(vehicle).__name__
        raise ConfigError(f"{what} is built on the flexible vehicle's eleven-state layout; the {name} "
                          f"vehicle has its own (docs/winged_cone.md §9)")


def deg(rad: float) -> float:
    return math.degrees(rad)


# --- a vehicle as plain data (the run description's ``vehicle``) --------------------------

def vehicle_spec(spec) -> "str | dict | None":
    """The plain-data form of a vehicle, as a run description stores it: ``None`` for the
    paper's vehicle, a packaged name (``"parker2007"``), or the complete parameter table
    of any other (a data file is read here, so that the run's key depends on the file's
    contents, not its name, and workers need not see the file).  Accepts any of those, a
    :class:`Vehicle` or :class:`VehicleParameters`."""
    from hyperftc.errors import ConfigError
    from hyperftc.vehicle.parameters import PACKAGED

    if spec is None or spec == "paper":
        return None
    if _winged_cone_name(spec):
        return WINGED_CONE
    if type(spec).__name__ == "WingedCone":
        if spec == _winged_cone():
            return WINGED_CONE
        raise ConfigError("a changed winged-cone vehicle is given by name with overrides "
                          "(--vehicle winged-cone --set NAME=VALUE), not as an object")
    if isinstance(spec, Vehicle):
        spec = spec.params
    if isinstance(spec, VehicleParameters):
        name, overrides = describe(spec)
        if not overrides:
            return None if name == "paper" else name
        return parameter_table(spec)
    if isinstance(spec, (str, Path)):
        if isinstance(spec, str) and spec in PACKAGED:
            return spec
        return vehicle_spec(VehicleParameters.from_toml(spec))
    if isinstance(spec, dict):
        return vehicle_spec(_from_table(spec))
    raise ConfigError(f"a vehicle is a packaged name ({', '.join([*PACKAGED, WINGED_CONE])}), "
                      f"a parameter file or a parameter table, got {spec!r}")


def parameter_table(params) -> dict:
    """Every parameter and model option of ``params`` as a plain dict (JSON-ready)."""
    d: dict[str, Any] = dict(params.as_dict())
    for k, v in params.options.items():
        d[k] = [list(i) for i in v] if k == "guidance" else v
    return d


@functools.lru_cache(maxsize=None)
def _packaged_table(name: str) -> dict:
    return parameter_table(VehicleParameters.from_name(name))


def packaged_table(name: str) -> dict:
    """:func:`parameter_table` of the packaged vehicle ``name`` (a fresh copy of one read)."""
    if name == WINGED_CONE:
        return parameter_table(_winged_cone().params)
    return dict(_packaged_table(name))


def _from_table(table: dict) -> VehicleParameters:
    from hyperftc.vehicle.parameters import OPTIONS

    values = {k: v for k, v in table.items() if k not in OPTIONS}
    options = {k: v for k, v in table.items() if k in OPTIONS}
    return VehicleParameters.from_mapping(values, source="vehicle table", options=options)


#: The winged-cone vehicle's name in a run description (``winged-cone`` is accepted too);
#: the vehicle itself is :class:`hyperftc.vehicle.winged_cone.WingedCone`.
WINGED_CONE = "winged_cone"


def _winged_cone_name(spec) -> bool:
    return isinstance(spec, str) and spec.strip().lower().replace("-", "_") == WINGED_CONE


@functools.lru_cache(maxsize=1)
def _winged_cone():
    from hyperftc.vehicle.winged_cone import WingedCone

    return WingedCone()


def vehicle_names() -> tuple[str, ...]:
    """Every packaged vehicle's name."""
    from hyperftc.vehicle.parameters import PACKAGED

    return (*PACKAGED, WINGED_CONE)


def resolve_vehicle(spec):
    """The vehicle of a spec (:func:`vehicle_spec`'s forms; packaged vehicles are read once):
    a :class:`Vehicle`, or the winged cone (:class:`~hyperftc.vehicle.winged_cone.WingedCone`)."""
    if isinstance(spec, Vehicle) or type(spec).__name__ == "WingedCone":
        return spec
    if _winged_cone_name(spec):
        return _winged_cone()
    if spec is None or spec == "paper":
        return Vehicle()
    if isinstance(spec, str):
        from hyperftc.vehicle.parameters import PACKAGED

        return Vehicle.from_name(spec) if spec in PACKAGED else Vehicle.from_toml(spec)
    if isinstance(spec, dict):
        return Vehicle(_from_table(spec))
    return resolve_vehicle(vehicle_spec(spec))


def describe(params) -> tuple[str, dict]:
    """``(name, overrides)``: the packaged vehicle nearest to ``params`` (fewest differing
    entries; the paper's on a tie) and the entries in which ``params`` differs from it, so
    that a run's configuration names what was flown (``"parker2007"``, no overrides)."""
    from hyperftc.vehicle.parameters import PACKAGED

    if not isinstance(params, VehicleParameters):  # the winged cone's parameters
        base = _winged_cone().params.as_dict()
        return WINGED_CONE, {k: v for k, v in params.as_dict().items() if base.get(k) != v}

    if params == VehicleParameters.paper():
        return "paper", {}
    mine = parameter_table(params)
    best: tuple[int, str, dict] | None = None
    for name in PACKAGED:
        base = packaged_table(name)
        diff = {k: v for k, v in mine.items() if base.get(k) != v}
        if best is None or len(diff) < best[0]:
            best = (len(diff), name, diff)
    assert best is not None
    return best[1], best[2]
