"""Typed, immutable vehicle parameters, loaded from the TOML data file.

The data file ``hyperftc/data/vehicle.toml`` carries the paper's Section 4
constants and Table 2 under the paper's names (``CL_alpha``, ``CM_delta_e``,
``N1_alpha2``, ...).  :class:`VehicleParameters` holds them; ``pack()`` lays
them out in a float array indexed by :data:`P` for the compiled kernels.

Besides the numeric parameters a data file may carry two non-numeric tables:
``[model]`` with ``thrust_model`` (``"dynamic_pressure"``, the paper's eq. (2), or
``"parker"``, Parker et al. 2007: thrust in lbf per ft, not scaled by qbar S),
``[reference]`` with the ``V`` (ft/s) and ``h`` (ft) of the vehicle's cruise scenario, and
``[guidance]``: guidance gains (fields of ``hyperftc.controllers.base.Guidance``) that
controllers with the default guidance use on this vehicle.
Other packaged vehicles are loaded by name (:data:`PACKAGED`, e.g. ``"parker2007"``).
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math
from importlib import resources
from pathlib import Path
from typing import Any, Mapping, cast

import numpy as np

from hyperftc.errors import ConfigError, ParameterError


@dataclasses.dataclass(frozen=True, slots=True)
class VehicleParameters:
    """All constants of the vehicle model (paper Sec. 4, Table 2); units ft, slug, s, rad."""

    # mass properties
    m: float
    Iyy: float
    g: float
    # geometry
    c_bar: float
    S: float
    z_T: float
    # atmosphere, eq. (3)
    rho0: float
    h0: float
    hs: float
    # structure, eq. (5)
    zeta1: float
    zeta2: float
    zeta3: float
    omega1: float
    omega2: float
    omega3: float
    # lift, eqs. (2), (4)
    CL_alpha: float
    CL_delta_e: float
    CL_0: float
    CL_eta1: float
    CL_eta2: float
    CL_eta3: float
    # drag
    CD_alpha2: float
    CD_alpha: float
    CD_delta_e2: float
    CD_delta_e: float
    CD_0: float
    CD_eta1: float
    CD_eta2: float
    CD_eta3: float
    # pitching moment
    CM_alpha2: float
    CM_alpha: float
    CM_0: float
    CM_delta_e: float
    CM_eta1: float
    CM_eta2: float
    CM_eta3: float
    # thrust
    CT_alpha3: float
    CT_alpha2: float
    CT_alpha: float
    CT_0: float
    CT_phi_alpha3: float
    CT_phi_alpha2: float
    CT_phi_alpha: float
    CT_phi_0: float
    CT_eta1: float
    CT_eta2: float
    CT_eta3: float
    # generalised elastic forces, eq. (6)
    N1_alpha2: float
    N1_alpha: float
    N1_0: float
    N1_delta_e: float
    N1_eta1: float
    N1_eta2: float
    N1_eta3: float
    N2_alpha2: float
    N2_alpha: float
    N2_0: float
    N2_delta_e: float
    N2_eta1: float
    N2_eta2: float
    N2_eta3: float
    N3_alpha2: float
    N3_alpha: float
    N3_0: float
    N3_delta_e: float
    N3_eta1: float
    N3_eta2: float
    N3_eta3: float
    # actuator position limits (our design choice; not in the paper)
    phi_min: float
    phi_max: float
    delta_e_min_deg: float
    delta_e_max_deg: float
    # validity range of the fits
    h_min: float
    h_max: float
    V_min: float
    V_max: float
    # model options (not packed as such, not in names()): the thrust form, the cruise condition
    thrust_model: str = "dynamic_pressure"
    cruise_velocity: float = 8000.0
    cruise_altitude: float = 80000.0
    guidance: tuple = ()  # ((name, value), ...): the vehicle's guidance gains (``[guidance]``)

    def __post_init__(self) -> None:
        items = self.guidance.items() if isinstance(self.guidance, Mapping) else self.guidance
        try:  # a mapping or (name, value) pairs (e.g. read back from a run's JSON config)
            object.__setattr__(self, "guidance", tuple(sorted(tuple(i) for i in items)))
        except TypeError:
            raise ParameterError(f"[guidance] must be a table of gains, got {self.guidance!r}") from None
        for item in self.guidance:
            if not (isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], str)
                    and isinstance(item[1], (int, float)) and not isinstance(item[1], bool)
                    and math.isfinite(item[1])):
                raise ParameterError(f"[guidance] entries must be name = number, got {item!r}")
        if self.thrust_model not in THRUST_MODELS:
            raise ParameterError(f"thrust_model must be one of {', '.join(THRUST_MODELS)}, "
                                 f"got {self.thrust_model!r}")
        for name in _number_fields(type(self)):  # type: ignore[arg-type]  # mypy finds a frozen dataclass's class unhashable
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(f"parameter {name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ParameterError(f"parameter {name} must be finite, got {value!r}")
            object.__setattr__(self, name, float(value))
        for name in ("m", "Iyy", "g", "c_bar", "S", "rho0", "hs",
                     "omega1", "omega2", "omega3", "cruise_velocity"):
            if getattr(self, name) <= 0.0:
                raise ParameterError(f"parameter {name} must be positive, got {getattr(self, name)}")
        for name in ("zeta1", "zeta2", "zeta3"):
            if getattr(self, name) < 0.0:
                raise ParameterError(f"parameter {name} must be non-negative")
        if not self.phi_min < self.phi_max:
            raise ParameterError("phi_min must be below phi_max")
        if not self.delta_e_min_deg < self.delta_e_max_deg:
            raise ParameterError("delta_e_min_deg must be below delta_e_max_deg")
        if not (self.h_min < self.h_max and 0.0 < self.V_min < self.V_max):
            raise ParameterError("validity range must satisfy h_min < h_max and 0 < V_min < V_max")

    # --- construction -----------------------------------------------------------------
    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The numeric parameters (packed in this order); the model options are apart."""
        return _names(cls)  # type: ignore[arg-type]  # mypy finds a frozen dataclass's class unhashable

    @property
    def options(self) -> dict[str, Any]:
        """The model options: thrust form and cruise condition (see the module docstring)."""
        return {n: getattr(self, n) for n in OPTIONS}

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], source: str = "parameters",
                     options: Mapping[str, Any] | None = None) -> "VehicleParameters":
        names = set(cls.names())
        unknown = sorted(set(values) - names)
        if unknown:
            raise ParameterError(f"{source}: unknown parameter name(s): {', '.join(unknown)}")
        missing = [n for n in cls.names() if n not in values]
        if missing:
            raise ParameterError(f"{source}: missing parameter(s): {', '.join(missing)}")
        return cls(**{n: values[n] for n in cls.names()}, **dict(options or {}))

    @classmethod
    def from_toml(cls, path: str | Path) -> "VehicleParameters":
        """Load a complete parameter file, or a packaged vehicle by name (:data:`PACKAGED`).

        Sections are for readability only, except ``[model]`` and ``[reference]`` (the model
        options, see the module docstring).  A name in :data:`PACKAGED` (no directory, no
        suffix) is the packaged file, even if a file of that name exists in the working
        directory.
        """
        if isinstance(path, str) and path in PACKAGED:
            return cls.from_name(path)
        path = Path(path)
        if not str(path).strip():
            raise ConfigError("the parameter file name is empty")
        from hyperftc.fileio import read_text

        try:
            missing = not path.exists()
        except OSError:
            missing = False  # reported by the reader (e.g. a name too long)
        if missing:
            raise ConfigError(f"parameter file not found: {path} (packaged vehicles: "
                              f"{', '.join(PACKAGED)})")
        text = read_text(path, "parameter file")
        return _from_text(text, str(path))

    @classmethod
    def from_name(cls, name: str) -> "VehicleParameters":
        """A packaged vehicle: ``"paper"`` (the default) or ``"parker2007"`` (read once)."""
        if name not in PACKAGED:
            raise ConfigError(f"unknown vehicle {name!r}; packaged: {', '.join(PACKAGED)}")
        return _packaged(PACKAGED[name])

    @classmethod
    def paper(cls) -> "VehicleParameters":
        """The paper's vehicle (Section 4, Table 2), from the packaged data file (read once)."""
        return _packaged("vehicle.toml")

    def replace(self, **overrides: Any) -> "VehicleParameters":
        """A copy with some parameters (or options) changed; unknown names raise
        :class:`ParameterError`."""
        unknown = sorted(set(overrides) - set(self.names()) - set(OPTIONS))
        if unknown:
            raise ParameterError(f"unknown parameter name(s): {', '.join(unknown)}")
        return dataclasses.replace(self, **overrides)

    def scaled(self, factors: Mapping[str, float]) -> "VehicleParameters":
        """A copy with each named parameter multiplied by its factor (uncertainty studies)."""
        unknown = sorted(set(factors) - set(self.names()))
        if unknown:
            raise ParameterError(f"unknown parameter name(s): {', '.join(unknown)}")
        return dataclasses.replace(self, **{k: getattr(self, k) * float(v) for k, v in factors.items()})

    def as_dict(self) -> dict[str, float]:
        return {n: getattr(self, n) for n in self.names()}

    def pack(self) -> np.ndarray:
        """The parameters as a float64 array indexed by :data:`P` (for the kernels).

        The named parameters come first, then the :data:`DERIVED` reciprocals, so that the
        kernels multiply where the equations divide by a parameter (a division costs
        several multiplications and numba cannot hoist it out of the simulation loop).
        """
        values = [getattr(self, n) for n in self.names()]
        values += [1.0 / getattr(self, base) for base in DERIVED.values()]
        values += list(THRUST_MODELS[self.thrust_model])
        values.append(FORM_CODE)
        return np.array(values, dtype=np.float64)

    # --- derived quantities -----------------------------------------------------------
    @property
    def delta_e_limits(self) -> tuple[float, float]:
        """Elevator position limits in rad."""
        return math.radians(self.delta_e_min_deg), math.radians(self.delta_e_max_deg)

    @property
    def phi_limits(self) -> tuple[float, float]:
        return self.phi_min, self.phi_max


#: Packaged vehicles: name -> data file in ``hyperftc/data``.
PACKAGED = {"paper": "vehicle.toml", "parker2007": "parker2007.toml"}

#: Model options (fields of :class:`VehicleParameters` outside :meth:`~VehicleParameters.names`)
#: -> (TOML table, key); ``guidance`` is the whole ``[guidance]`` table.
OPTIONS = {"thrust_model": ("model", "thrust_model"),
           "cruise_velocity": ("reference", "V"), "cruise_altitude": ("reference", "h"),
           "guidance": ("guidance", None)}

#: Thrust forms -> the packed pair (thrust_qS, thrust_1): T = (thrust_qS qbar S + thrust_1)
#: (C_T(alpha) + C_T^phi(alpha) phi + C_T^eta . eta), so one formula serves both.
THRUST_MODELS = {"dynamic_pressure": (1.0, 0.0), "parker": (0.0, 1.0)}


@functools.cache
def _names(cls) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls) if f.name not in OPTIONS)


@functools.cache
def _number_fields(cls) -> tuple[str, ...]:
    """Every field that holds a number (the parameters and the numeric options)."""
    return tuple(f.name for f in dataclasses.fields(cls) if f.name not in ("thrust_model", "guidance"))


@functools.lru_cache(maxsize=None)
def _packaged(filename: str) -> VehicleParameters:
    text = resources.files("hyperftc.data").joinpath(filename).read_text()
    return _from_text(text, filename)


def _from_text(text: str, source: str) -> VehicleParameters:
    from hyperftc.fileio import parse_toml

    doc = parse_toml(text, source)
    options: dict[str, Any] = {}
    for field, (table, key) in OPTIONS.items():
        section = doc.get(table) if key is not None else None
        if isinstance(section, dict) and key in section:
            options[field] = section[key]
    if isinstance(doc.get("guidance"), dict):
        options["guidance"] = tuple(sorted(doc.pop("guidance").items()))
    for table in {t for t, k in OPTIONS.values() if k is not None}:
        section = doc.get(table)
        if isinstance(section, dict):
            extra = sorted(set(section) - {k for t, k in OPTIONS.values() if t == table})
            if extra:
                raise ParameterError(f"{source}: unknown key(s) in [{table}]: {', '.join(extra)}")
            del doc[table]
    if "cruise_altitude" in options and "cruise_velocity" not in options \
            or "cruise_velocity" in options and "cruise_altitude" not in options:
        raise ParameterError(f"{source}: [reference] needs both V and h")
    if "thrust_model" in options and not isinstance(options["thrust_model"], str):
        raise ParameterError(f"{source}: [model] thrust_model must be a string")
    return VehicleParameters.from_mapping(_flatten_doc(doc, source), source=source,
                                          options=options)


def _flatten_doc(doc: dict, source: str) -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in doc.items():
        items = value.items() if isinstance(value, dict) else [(key, value)]
        for name, v in items:
            if isinstance(v, dict):
                raise ParameterError(f"{source}: nested table {key}.{name} is not a parameter")
            if name in flat:
                raise ParameterError(f"{source}: parameter {name} given twice")
            flat[name] = v
    return flat


#: Derived entries of the packed array: name -> the parameter it is the reciprocal of.
DERIVED = {"inv_m": "m", "inv_Iyy": "Iyy", "inv_hs": "hs"}

#: Packed entries of the thrust form (:data:`THRUST_MODELS`), after the :data:`DERIVED` ones.
THRUST_FORM = ("thrust_qS", "thrust_1")

#: The packed array's last entry (``P.form``): the vehicle form the controllers' model terms
#: dispatch on (:mod:`hyperftc.vehicle.terms`); this vehicle's is 0.
FORM_CODE = 0.0

#: Index of each parameter in the packed array (``p[P.CL_alpha]`` in kernels), followed
#: by the :data:`DERIVED` entries and the :data:`THRUST_FORM` pair.  (Any to mypy, which
#: cannot see members named at run time.)
P: Any = cast(Any, enum.IntEnum("P", [(name, i) for i, name in
                                      enumerate(VehicleParameters.names() + tuple(DERIVED) + THRUST_FORM
                                                + ("form",))]))
N_PARAMS = len(P)


class X(enum.IntEnum):
    """State order, paper eqs. (1) and (5)."""

    V = 0
    h = 1
    gamma = 2
    theta = 3
    Q = 4
    eta1 = 5
    eta1_dot = 6
    eta2 = 7
    eta2_dot = 8
    eta3 = 9
    eta3_dot = 10


class U(enum.IntEnum):
    """Control order: fuel equivalence ratio, elevator deflection (rad)."""

    phi = 0
    delta_e = 1


STATE_NAMES = tuple(x.name for x in X)
CONTROL_NAMES = tuple(u.name for u in U)
N_STATES = len(X)
N_CONTROLS = len(U)
