"""Layout and parameters of the winged-cone vehicle (:mod:`hyperftc.vehicle.winged_cone`).

The named state, input and packed-parameter orders (:class:`X`, :class:`U`, :class:`P`),
the units, the trim unknowns, the features the vehicle has, the control-oriented terms it
declares, and :class:`WingedConeParameters`, loaded from ``hyperftc/data/winged_cone.toml``
(docs/winged_cone.md gives every value's source).
"""

from __future__ import annotations

import dataclasses
import enum
import math
from importlib import resources
from pathlib import Path
from typing import Any, cast

import numpy as np

from hyperftc.errors import ConfigError, ParameterError

NAME = "winged_cone"


class X(enum.IntEnum):
    """State order."""

    V = 0
    gamma = 1
    h = 2
    alpha = 3
    q = 4
    beta = 5
    beta_dot = 6


class U(enum.IntEnum):
    """Input order: throttle command, elevator deflection (rad)."""

    beta_c = 0
    delta_e = 1


class FX(enum.IntEnum):
    """The flight layout, in which the simulator flies the vehicle: the house's flight
    header (V, h, gamma, theta, Q: what the sensors measure and every controller reads, in
    the flexible vehicle's order) and then this vehicle's own states; theta = alpha + gamma,
    Q = q (docs/winged_cone.md, "Flying it")."""

    V = 0
    h = 1
    gamma = 2
    theta = 3
    Q = 4
    beta = 5
    beta_dot = 6


STATE_NAMES = tuple(x.name for x in X)
FLIGHT_NAMES = tuple(x.name for x in FX)
INPUT_NAMES = tuple(u.name for u in U)
STATE_UNITS = {"V": "ft/s", "gamma": "rad", "h": "ft", "alpha": "rad", "q": "rad/s",
               "beta": "-", "beta_dot": "1/s"}
INPUT_UNITS = {"beta_c": "-", "delta_e": "rad"}
FLIGHT_UNITS = {"V": "ft/s", "h": "ft", "gamma": "rad", "theta": "rad", "Q": "rad/s",
                "beta": "1", "beta_dot": "1/s"}
#: The packed array's last entry: the vehicle form the controllers' model terms dispatch on
#: (:mod:`hyperftc.vehicle.terms`).
FORM_CODE = 1.0
#: What trim solves for (V, h, gamma given; q = beta_dot = 0, beta_c = beta).
TRIM_UNKNOWNS = ("alpha", "beta", "delta_e")
#: Outputs of the linear model: the airframe states.
OUTPUT_NAMES = ("V", "gamma", "h", "alpha", "q")
N_STATES, N_INPUTS = len(X), len(U)
#: What this vehicle has, for a controller to check (:meth:`WingedCone.require`).
FEATURES = {"elastic": False, "engine_dynamics": True, "elevator_lift": False,
            "thrust_moment": False, "mach_dependence": False, "rotating_earth": False}
#: The control-oriented terms of :func:`control_terms`, in its order.
CONTROL_TERMS = {
    "Q0": "q_dot at delta_e = 0 (rad/s^2)",
    "Qc": "d q_dot / d delta_e, the elevator's pitch effectiveness (1/s^2)",
    "V0": "V_dot at beta = 0 on the thrust fit's branch of the state's beta (ft/s^2)",
    "Vc": "d V_dot / d beta, the thrust's effectiveness (ft/s^2)",
    "gamma_dot": "flight-path rate (rad/s), independent of the inputs",
    "h_dot": "climb rate V sin(gamma) (ft/s)",
}


@dataclasses.dataclass(frozen=True, slots=True)
class WingedConeParameters:
    """The constants of ``hyperftc/data/winged_cone.toml`` (ft, slug, s, rad)."""

    m: float
    Iyy: float
    S: float
    c_bar: float
    R_E: float
    mu: float
    rho0: float
    h0: float
    hs: float
    CL_alpha: float
    CD_alpha2: float
    CD_alpha: float
    CD_0: float
    CT_beta: float
    CT_high_0: float
    CT_high_beta: float
    beta_kink: float
    CM_alpha2: float
    CM_alpha: float
    CM_0: float
    CMq_alpha2: float
    CMq_alpha: float
    CMq_0: float
    c_e: float
    zeta: float
    omega_n: float
    beta_c_min: float
    beta_c_max: float
    delta_e_min_deg: float
    delta_e_max_deg: float
    alpha_min_deg: float
    alpha_max_deg: float
    V_min: float
    V_max: float
    h_min: float
    h_max: float
    cruise_velocity: float = 15060.0
    cruise_altitude: float = 110000.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ParameterError(f"parameter {f.name} must be a finite number, got {v!r}")
            object.__setattr__(self, f.name, float(v))
        for name in ("m", "Iyy", "S", "c_bar", "R_E", "mu", "rho0", "hs", "omega_n"):
            if getattr(self, name) <= 0.0:
                raise ParameterError(f"parameter {name} must be positive, got {getattr(self, name)}")
        if self.zeta < 0.0:
            raise ParameterError("parameter zeta must be non-negative")
        for lo, hi in (("beta_c_min", "beta_c_max"), ("delta_e_min_deg", "delta_e_max_deg"),
                       ("alpha_min_deg", "alpha_max_deg"), ("V_min", "V_max"), ("h_min", "h_max")):
            if not getattr(self, lo) < getattr(self, hi):
                raise ParameterError(f"{lo} must be below {hi}")
        if self.V_min <= 0.0:
            raise ParameterError("V_min must be positive")

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The packed parameters, in order (the cruise condition is not packed)."""
        return _NAMES

    @classmethod
    def default(cls) -> WingedConeParameters:
        """The packaged data file."""
        return _from_text(resources.files("hyperftc.data").joinpath("winged_cone.toml").read_text(),
                          "winged_cone.toml")

    @classmethod
    def from_toml(cls, path: str | Path) -> WingedConeParameters:
        from hyperftc.fileio import read_text

        if not Path(path).exists():
            raise ConfigError(f"parameter file not found: {path}")
        return _from_text(read_text(Path(path), "parameter file"), str(path))

    def replace(self, **overrides: float) -> WingedConeParameters:
        unknown = sorted(set(overrides) - {f.name for f in dataclasses.fields(self)})
        if unknown:
            raise ParameterError(f"unknown parameter name(s): {', '.join(unknown)}")
        return dataclasses.replace(self, **overrides)

    def pack(self) -> np.ndarray:
        """The float64 array indexed by :class:`P`: the parameters, then the reciprocals
        :data:`DERIVED` (the kernels multiply where the equations divide)."""
        values = [getattr(self, n) for n in _NAMES] + [1.0 / getattr(self, b) for b in DERIVED.values()]
        return np.array(values + [FORM_CODE], dtype=np.float64)

    @property
    def delta_e_limits(self) -> tuple[float, float]:
        return math.radians(self.delta_e_min_deg), math.radians(self.delta_e_max_deg)

    @property
    def beta_c_limits(self) -> tuple[float, float]:
        return self.beta_c_min, self.beta_c_max

    # the names the simulator's run path reads of every vehicle (the throttle is its first
    # input, where the flexible vehicle has the fuel ratio phi)
    @property
    def phi_min(self) -> float:
        return self.beta_c_min

    @property
    def phi_max(self) -> float:
        return self.beta_c_max

    @property
    def phi_limits(self) -> tuple[float, float]:
        return self.beta_c_min, self.beta_c_max

    @property
    def options(self) -> dict:
        return {}

    def plant_step_limit(self) -> tuple[float, str]:
        """The longest RK4 step the simulator accepts for these parameters, and why
        (:meth:`hyperftc.vehicle.winged_cone.WingedCone.plant_step_limit`)."""
        from hyperftc.vehicle.winged_cone import WingedCone

        return WingedCone(self).plant_step_limit()

    @property
    def guidance(self) -> tuple:
        """This vehicle's own guidance gains (none: the controllers' defaults)."""
        return ()

    def as_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def scaled(self, factors) -> WingedConeParameters:
        """A copy with each named parameter multiplied by its factor (uncertainty studies);
        :data:`ALIASES` name the flexible vehicle's coefficients by this vehicle's."""
        factors = {ALIASES.get(k, k): float(v) for k, v in factors.items()}
        unknown = sorted(set(factors) - set(_NAMES))
        if unknown:
            raise ParameterError(f"unknown parameter name(s) of the {NAME} vehicle: {', '.join(unknown)}")
        return dataclasses.replace(self, **{k: getattr(self, k) * v for k, v in factors.items()})

    @property
    def alpha_limits(self) -> tuple[float, float]:
        return math.radians(self.alpha_min_deg), math.radians(self.alpha_max_deg)


_OPTIONS = {"cruise_velocity": ("reference", "V"), "cruise_altitude": ("reference", "h")}
_NAMES = tuple(f.name for f in dataclasses.fields(WingedConeParameters) if f.name not in _OPTIONS)
#: Derived packed entries: name -> the parameter it is the reciprocal of.
DERIVED = {"inv_m": "m", "inv_Iyy": "Iyy", "inv_hs": "hs"}
#: Index of each packed parameter (``p[P.CL_alpha]`` in the kernels).
# built from the names at run time: typed Any (mypy cannot see its members), as parameters.P
P: Any = cast(Any, enum.IntEnum("P", [(n, i) for i, n in enumerate(_NAMES + tuple(DERIVED) + ("form",))]))
#: The flexible vehicle's coefficient names that mean one of this vehicle's (a condition's
#: ``model_errors`` on ``CM_delta_e`` scales the elevator's moment coefficient c_e).
ALIASES = {"CM_delta_e": "c_e"}


def _from_text(text: str, source: str) -> WingedConeParameters:
    from hyperftc.fileio import parse_toml

    doc = parse_toml(text, source)
    ref = doc.pop("reference", {})
    values = {}
    for key, section in doc.items():
        for name, v in (section.items() if isinstance(section, dict) else [(key, section)]):
            if name in values:
                raise ParameterError(f"{source}: parameter {name} given twice")
            values[name] = v
    unknown = sorted(set(values) - set(_NAMES))
    missing = [n for n in _NAMES if n not in values]
    if unknown or missing:
        raise ParameterError(f"{source}: unknown {', '.join(unknown) or '-'}; "
                             f"missing {', '.join(missing) or '-'}")
    extra = sorted(set(ref) - {"V", "h"})
    if extra:
        raise ParameterError(f"{source}: unknown key(s) in [reference]: {', '.join(extra)}")
    options = {f: ref[k] for f, (_, k) in _OPTIONS.items() if k in ref}
    return WingedConeParameters(**values, **options)
