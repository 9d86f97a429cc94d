"""The NASA winged-cone generic hypersonic vehicle (GHV), longitudinal, rigid, second-order engine.

The vehicle of Shaughnessy, Pinckney, McMinn, Cruz & Kelley, NASA TM-102610 (1990), in the
longitudinal form of Marrison & Stengel, JGCD 21(1), 1998 and Wang & Stengel, JGCD 23(4),
2000 (their eqs. 20-30 and 35), with the curve fits evaluated at Mach 15 as in Xu,
Mirmirani & Ioannou, JGCD 27(5), 2004.  docs/winged_cone.md gives the equations, every
constant's source and where the sources disagree.

State ``x`` (:class:`X`): V ft/s, gamma rad, h ft, alpha rad, q rad/s, beta (throttle, -),
beta_dot 1/s.  Input ``u`` (:class:`U`): beta_c (-), delta_e rad.  ``p`` is the packed
parameter array (:class:`P`), from :meth:`WingedConeParameters.pack`.  The equations are
written once, in the kernels below; :class:`WingedCone` calls them.  The layout and the
parameters are in :mod:`hyperftc.vehicle.winged_cone_parameters`.  The vehicle is not
flown by the simulator in its flight layout (:class:`FX`: the house's flight header V, h,
gamma, theta, Q, then beta, beta_dot), and every controller's model terms reach
:func:`flight_control_terms` through :mod:`hyperftc.vehicle.terms`; :func:`load` is its
name hook.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np
from scipy import optimize

from hyperftc.errors import ConfigError, StateError, TrimError
from hyperftc.numerics import kernel
from hyperftc.trig import ANGLE_LIMIT, sincos
from hyperftc.vehicle.winged_cone_parameters import (
    CONTROL_TERMS,
    FEATURES,
    FLIGHT_NAMES,
    FLIGHT_UNITS,
    FX,
    INPUT_NAMES,
    INPUT_UNITS,
    N_INPUTS,
    N_STATES,
    NAME,
    OUTPUT_NAMES,
    STATE_NAMES,
    STATE_UNITS,
    TRIM_UNKNOWNS,
    P,
    U,
    WingedConeParameters,
    X,
)

__all__ = ["WingedCone", "WingedConeParameters", "WingedConeTrim", "WingedConeLinear", "Forces",
           "ControlTerms", "X", "U", "P", "STATE_NAMES", "INPUT_NAMES", "STATE_UNITS",
           "INPUT_UNITS", "TRIM_UNKNOWNS", "OUTPUT_NAMES", "FEATURES", "CONTROL_TERMS", "NAME",
           "derivatives", "forces", "rk4_step", "control_terms", "load", "FX", "FLIGHT_NAMES",
           "FlightTrim", "to_flight", "from_flight", "flight_control_terms"]

# --- the equations, written once ------------------------------------------------------


@kernel(inline=True)
def density(h, p):
    """Exponential atmosphere: rho = rho0 exp(-(h - h0)/hs) (Wang & Stengel eq. A7)."""
    return p[P.rho0] * np.exp((p[P.h0] - h) * p[P.inv_hs])


@kernel(inline=True)
def thrust_coefficient(beta, p):
    """C_T(beta): CT_beta beta below the kink, CT_high_0 + CT_high_beta beta above
    (Wang & Stengel eq. A10 at Mach 15, as Xu et al. 2004)."""
    if beta.real < p[P.beta_kink].real:
        return p[P.CT_beta] * beta
    return p[P.CT_high_0] + p[P.CT_high_beta] * beta


@kernel(inline=True)
def thrust_slope(beta, p):
    """d C_T / d beta on the branch of ``beta``."""
    if beta.real < p[P.beta_kink].real:
        return p[P.CT_beta] + 0.0 * beta
    return p[P.CT_high_beta] + 0.0 * beta


@kernel(inline=True)
def forces_s(V, alpha, q, beta, de, p, rho):
    """T, D, L (lbf) and M_yy (lbf ft) at speed ``V``, angle of attack ``alpha``, pitch
    rate ``q``, engine state ``beta``, elevator ``de`` and density ``rho``: Wang & Stengel
    eqs. 25-29 with the coefficients of eqs. A8-A13 at Mach 15.  The thrust follows the
    engine state beta, not the command.  (Scalars: both layouts, :class:`X` and the
    flight layout :class:`FX`, call it.)"""
    a2 = alpha * alpha
    qS = 0.5 * rho * V * V * p[P.S]
    CL = p[P.CL_alpha] * alpha
    CD = p[P.CD_alpha2] * a2 + p[P.CD_alpha] * alpha + p[P.CD_0]
    CT = thrust_coefficient(beta, p)
    CM_a = p[P.CM_alpha2] * a2 + p[P.CM_alpha] * alpha + p[P.CM_0]
    CM_q = (0.5 * p[P.c_bar] / V) * q * (p[P.CMq_alpha2] * a2 + p[P.CMq_alpha] * alpha + p[P.CMq_0])
    CM_de = p[P.c_e] * (de - alpha)
    return qS * CT, qS * CD, qS * CL, qS * p[P.c_bar] * (CM_a + CM_q + CM_de)


@kernel(inline=True)
def forces_rho(x, de, p, rho):
    """:func:`forces_s` at the state ``x`` (layout :class:`X`)."""
    return forces_s(x[X.V], x[X.alpha], x[X.q], x[X.beta], de, p, rho)


@kernel
def forces(x, u, p):
    """``(T, D, L, M)`` at the state and input (:func:`forces_rho`)."""
    return forces_rho(x, u[1], p, density(x[X.h], p))


@kernel(inline=True)
def terms_s(V, gamma, h, alpha, q, beta, beta_dot, beta_c, de, p, rho):
    """The state derivative as a 7-tuple in the order of :class:`X` (Wang & Stengel eqs.
    20-24 and 35), the equations written once:

    V_dot = (T cos a - D)/m - mu sin(g)/r^2,
    gamma_dot = (L + T sin a)/(m V) - (mu - V^2 r) cos(g)/(V r^2),
    h_dot = V sin g, alpha_dot = q - gamma_dot, q_dot = M_yy/I_yy,
    beta_ddot = -2 zeta w_n beta_dot - w_n^2 beta + w_n^2 beta_c,  r = h + R_E.
    """
    T, D, L, M = forces_s(V, alpha, q, beta, de, p, rho)
    sa, ca = sincos(alpha)
    sg, cg = sincos(gamma)
    r = h + p[P.R_E]
    mu = p[P.mu]
    inv_r2 = 1.0 / (r * r)
    gamma_dot = (L + T * sa) * p[P.inv_m] / V - (mu - V * V * r) * cg * inv_r2 / V
    wn = p[P.omega_n]
    return (
        (T * ca - D) * p[P.inv_m] - mu * sg * inv_r2,  # V
        gamma_dot,  # gamma
        V * sg,  # h
        q - gamma_dot,  # alpha
        M * p[P.inv_Iyy],  # q
        beta_dot,  # beta
        -2.0 * p[P.zeta] * wn * beta_dot - wn * wn * (beta - beta_c),  # beta_dot
    )


@kernel(inline=True)
def derivative_terms_rho(x, beta_c, de, p, rho):
    """:func:`terms_s` at the state ``x`` (layout :class:`X`)."""
    return terms_s(x[X.V], x[X.gamma], x[X.h], x[X.alpha], x[X.q], x[X.beta], x[X.beta_dot],
                   beta_c, de, p, rho)


@kernel(inline=True)
def derivatives_into(x, u, p, out):
    """:func:`derivative_terms_rho` at the state's density, written to ``out``."""
    d = derivative_terms_rho(x, u[0], u[1], p, density(x[X.h], p))
    for i in range(N_STATES):
        out[i] = d[i]


@kernel
def derivatives(x, u, p):
    """The state derivative as a new array (same dtype as ``x``)."""
    out = np.empty_like(x)
    derivatives_into(x, u, p, out)
    return out


# --- the flight layout: the simulator's (docs/winged_cone.md, "Flying it") ----------------
# positions in terms_s' tuple (plain ints: numba indexes a tuple by a constant)
_IV, _IG, _IH, _IA, _IQ, _IB, _IBD = (int(X.V), int(X.gamma), int(X.h), int(X.alpha), int(X.q),
                                      int(X.beta), int(X.beta_dot))


@kernel(inline=True)
def flight_terms(f, beta_c, de, p, rho):
    """The derivative of the flight state ``f`` (layout :class:`FX`: V, h, gamma, theta,
    Q, beta, beta_dot) from :func:`terms_s`, with alpha = theta - gamma and
    theta_dot = alpha_dot + gamma_dot = Q."""
    d = terms_s(f[FX.V], f[FX.gamma], f[FX.h], f[FX.theta] - f[FX.gamma], f[FX.Q], f[FX.beta],
                f[FX.beta_dot], beta_c, de, p, rho)
    return d[_IV], d[_IH], d[_IG], f[FX.Q], d[_IQ], d[_IB], d[_IBD]


@kernel(inline=True)
def rk4_step(f, u, p, dt, tmp):
    """One classical Runge-Kutta step of the flight state ``f`` (:class:`FX`) with the
    input held, in place (``tmp``: a 7-element work array for the stage states): the
    simulator's plant element for this vehicle."""
    bc = u[0]
    de = u[1]
    k1 = flight_terms(f, bc, de, p, density(f[FX.h], p))
    for i in range(N_STATES):
        tmp[i] = f[i] + 0.5 * dt * k1[i]
    k2 = flight_terms(tmp, bc, de, p, density(tmp[FX.h], p))
    for i in range(N_STATES):
        tmp[i] = f[i] + 0.5 * dt * k2[i]
    k3 = flight_terms(tmp, bc, de, p, density(tmp[FX.h], p))
    for i in range(N_STATES):
        tmp[i] = f[i] + dt * k3[i]
    k4 = flight_terms(tmp, bc, de, p, density(tmp[FX.h], p))
    h6 = dt / 6.0
    for i in range(N_STATES):
        f[i] += h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@kernel
def rk4_steps(f, u, p, dt, n):
    """``n`` :func:`rk4_step` s in place on the flight state ``f`` (the plain Python entry point)."""
    tmp = np.empty_like(f)
    for _ in range(n):
        rk4_step(f, u, p, dt, tmp)


def to_flight(x) -> np.ndarray:
    """The flight state (:class:`FX`) of a state in the papers' layout (:class:`X`)."""
    x = np.asarray(x)
    f = np.empty(N_STATES, dtype=x.dtype)
    for name in ("V", "h", "gamma", "beta", "beta_dot"):
        f[FX[name]] = x[X[name]]
    f[FX.theta] = x[X.alpha] + x[X.gamma]
    f[FX.Q] = x[X.q]
    return f


def from_flight(f) -> np.ndarray:
    """The state in the papers' layout (:class:`X`) of a flight state (:class:`FX`)."""
    f = np.asarray(f)
    x = np.empty(N_STATES, dtype=f.dtype)
    for name in ("V", "h", "gamma", "beta", "beta_dot"):
        x[X[name]] = f[FX[name]]
    x[X.alpha] = f[FX.theta] - f[FX.gamma]
    x[X.q] = f[FX.Q]
    return x


@kernel(inline=True)
def pitch_velocity_terms(V, gamma, h, alpha, q, beta, p, rho):
    """q_dot = Q0 + Qc delta_e and V_dot = V0 + Vc beta from :func:`terms_s` (q_dot is
    affine in delta_e; V_dot in beta on the thrust fit's branch of the state's beta):
    Qc = qbar S c_bar c_e / I_yy, Vc = qbar S (dC_T/d beta) cos(alpha) / m.  Returns
    ``(Q0, Qc, V0, Vc, gamma_dot, h_dot)``."""
    d0 = terms_s(V, gamma, h, alpha, q, beta, 0.0, beta, 0.0, p, rho)
    d1 = terms_s(V, gamma, h, alpha, q, beta, 0.0, beta, 1.0, p, rho)
    _, ca = sincos(alpha)
    Vc = 0.5 * rho * V * V * p[P.S] * thrust_slope(beta, p) * ca * p[P.inv_m]
    return d0[_IQ], d1[_IQ] - d0[_IQ], d0[_IV] - Vc * beta, Vc, d0[_IG], d0[_IH]


@kernel
def control_terms(x, p):
    """The control-oriented terms :data:`CONTROL_TERMS` at the state ``x`` (:class:`X`):
    ``(Q0, Qc, V0, Vc, gamma_dot, h_dot)``; they reproduce the plant's q_dot, V_dot,
    gamma_dot and h_dot exactly."""
    return pitch_velocity_terms(x[X.V], x[X.gamma], x[X.h], x[X.alpha], x[X.q], x[X.beta], p,
                                density(x[X.h], p))


@kernel(inline=True)
def flight_control_terms(f, beta_c, de_min, de_max, p):
    """The controllers' control-oriented terms at the flight state ``f`` (:class:`FX`), in
    the form and order of the flexible vehicle's
    :func:`~hyperftc.vehicle.dynamics.control_terms`: ``(V0, Vc, Q0, Qc, G0, Ga, de_eq,
    h_dot)``.  V_dot = V0 + Vc beta (the engine state, which the throttle command drives
    through the engine's second-order lag); q_dot = Q0 + Qc delta_e; ``de_eq = -Q0/Qc``
    clipped to [de_min, de_max]; G0 the flight-path rate (the elevator makes no lift
    here) and Ga = qbar S C_L,alpha / (m V) the lift's slope; ``beta_c`` is not used (no
    thrust moment)."""
    V = f[FX.V]
    gamma = f[FX.gamma]
    alpha = f[FX.theta] - gamma
    rho = density(f[FX.h], p)
    Q0, Qc, V0, Vc, G0, h_dot = pitch_velocity_terms(V, gamma, f[FX.h], alpha, f[FX.Q],
                                                     f[FX.beta], p, rho)
    de = min(max(-Q0 / Qc, de_min), de_max)
    Ga = 0.5 * rho * V * p[P.S] * p[P.CL_alpha] * p[P.inv_m]
    return V0, Vc, Q0, Qc, G0, Ga, de, h_dot


# --- the vehicle ----------------------------------------------------------------------


class Forces(NamedTuple):
    """Thrust, drag, lift (lbf) and pitching moment M_yy (lbf ft)."""

    T: float
    D: float
    L: float
    M: float


ControlTerms = NamedTuple("ControlTerms", [(n, float) for n in CONTROL_TERMS])  # type: ignore[misc]  # names from the layout


@dataclasses.dataclass(frozen=True)
class WingedConeTrim:
    """An equilibrium: ``state`` (7,), ``control`` ``[beta_c, delta_e]``; ``residual`` is
    the max |scaled residual| (forces / (qbar S), moment / (qbar S c_bar))."""

    velocity: float
    altitude: float
    flight_path_angle: float
    state: np.ndarray
    control: np.ndarray
    residual: float

    @property
    def alpha(self) -> float:
        return float(self.state[X.alpha])

    @property
    def beta(self) -> float:
        return float(self.state[X.beta])

    @property
    def delta_e(self) -> float:
        return float(self.control[U.delta_e])

    @property
    def phi(self) -> float:
        """The first input at trim (the throttle; the flexible vehicle's fuel ratio phi)."""
        return float(self.control[U.beta_c])

    def as_dict(self) -> dict:
        return {"velocity": self.velocity, "altitude": self.altitude,
                "flight_path_angle": self.flight_path_angle, "alpha_deg": math.degrees(self.alpha),
                "beta": self.beta, "elevator_deg": math.degrees(self.delta_e),
                "residual": self.residual}


@dataclasses.dataclass(frozen=True)
class FlightTrim:
    """A trim as the simulator uses it: ``state`` in the flight layout (:class:`FX`); every
    other attribute (``control``, ``alpha``, ``phi``: the throttle, ``delta_e``...) is the
    :class:`WingedConeTrim` ``trim``'s."""

    trim: WingedConeTrim
    state: np.ndarray

    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.trim, name)


@functools.lru_cache(maxsize=16)
def _plant_step_limit(params: WingedConeParameters) -> tuple[float, str]:
    ghv = WingedCone(params)
    lin = ghv.linearize(ghv.trim(check_limits=False))
    fastest = float(np.max(np.abs(np.linalg.eigvals(lin.A))))
    return 2.78 / fastest, f"RK4 is unstable on the fastest pole ({fastest:.3g} rad/s) beyond it"


@dataclasses.dataclass(frozen=True)
class WingedConeLinear:
    """dx_dot = A dx + B du about a trim; outputs :data:`OUTPUT_NAMES` (deviations)."""

    A: np.ndarray
    B: np.ndarray
    trim: WingedConeTrim

    @property
    def C(self) -> np.ndarray:
        return np.eye(N_STATES)[[X[n] for n in OUTPUT_NAMES]]

    @property
    def D(self) -> np.ndarray:
        return np.zeros((len(OUTPUT_NAMES), N_INPUTS))

    def poles(self) -> np.ndarray:
        return np.sort_complex(np.linalg.eigvals(self.A))

    def airframe_poles(self) -> np.ndarray:
        """Poles of the airframe states (V, gamma, h, alpha, q) alone, engine held."""
        idx = [X[n] for n in OUTPUT_NAMES]
        return np.sort_complex(np.linalg.eigvals(self.A[np.ix_(idx, idx)]))

    def to_statespace(self):
        """A ``control.StateSpace`` with named inputs, states and outputs."""
        import control

        return control.ss(self.A, self.B, self.C, self.D, inputs=list(INPUT_NAMES),
                          states=list(STATE_NAMES), outputs=list(OUTPUT_NAMES),
                          name=f"winged_cone_V{self.trim.velocity:g}_h{self.trim.altitude:g}")


class WingedCone:
    """The winged-cone vehicle; ``WingedCone()`` has the packaged data."""

    name = NAME
    state_names = STATE_NAMES
    input_names = INPUT_NAMES
    state_units = STATE_UNITS
    input_units = INPUT_UNITS
    trim_unknowns = TRIM_UNKNOWNS
    features = FEATURES
    control_term_names = tuple(CONTROL_TERMS)

    def __init__(self, params: WingedConeParameters | None = None):
        self.params = WingedConeParameters.default() if params is None else params
        self._packed = self.params.pack()
        self._packed.setflags(write=False)

    @classmethod
    def from_toml(cls, path: str | Path) -> WingedCone:
        return cls(WingedConeParameters.from_toml(path))

    def with_overrides(self, **overrides: float) -> WingedCone:
        return WingedCone(self.params.replace(**overrides))

    @property
    def packed(self) -> np.ndarray:
        """The parameters as the kernels' float array (read-only, indexed by :class:`P`)."""
        return self._packed

    @property
    def input_limits(self) -> dict[str, tuple[float, float]]:
        """Position limits of the inputs (beta_c -, delta_e rad); our choice, see the docs."""
        return {"beta_c": self.params.beta_c_limits, "delta_e": self.params.delta_e_limits}

    @property
    def cruise(self) -> tuple[float, float]:
        """The published cruise condition (V ft/s, h ft)."""
        return self.params.cruise_velocity, self.params.cruise_altitude

    def __repr__(self) -> str:
        return f"WingedCone(m={self.params.m}, Iyy={self.params.Iyy}, S={self.params.S})"

    def __eq__(self, other) -> bool:
        return isinstance(other, WingedCone) and self.params == other.params

    def __hash__(self) -> int:
        return hash(self.params)

    def scaled(self, factors) -> WingedCone:
        """A copy with named parameters multiplied by factors (:meth:`WingedConeParameters.scaled`)."""
        return WingedCone(self.params.scaled(factors))

    # flying it: what the simulator's run path asks of a vehicle (docs/winged_cone.md) ------
    #: the simulator flies the flight layout :class:`FX`, and its plant element is this
    #: vehicle's RK4 step on it
    flight_names = FLIGHT_NAMES
    flight_units = FLIGHT_UNITS
    elastic = False

    @property
    def maneuver_profile(self) -> tuple[float, float, float, float]:
        """``(V0, V_final, h0, h_final)`` of this vehicle's ``maneuver`` scenario: the
        paper's climb and acceleration (t = 100-400 s, eqs. 55-56) scaled to the envelope
        of the Mach-15 fits: +1000 ft/s and +10,000 ft from the cruise condition (our
        choice; docs/winged_cone.md)."""
        V, h = self.cruise
        return V, V + 1000.0, h, h + 10000.0

    @property
    def plant(self):
        """The loop's plant element: :func:`rk4_step` on the flight layout."""
        return rk4_step

    def flight_trim(self, velocity: float, altitude: float, flight_path_angle: float = 0.0) -> FlightTrim:
        """:meth:`trim` with its state in the flight layout (:class:`FX`)."""
        tp = self.trim(velocity, altitude, flight_path_angle)
        f = to_flight(tp.state)
        f.setflags(write=False)
        return FlightTrim(tp, f)

    def plant_step_limit(self) -> tuple[float, str]:
        """The longest RK4 step the simulator accepts, and why: RK4's stability interval
        |h lambda| < 2.78 on the fastest pole of the linear model at the cruise trim (the
        short period's unstable root and the engine's 5 rad/s are far below 100 Hz)."""
        return _plant_step_limit(self.params)

    def require(self, *features: str) -> None:
        """Raise :class:`ConfigError` if this vehicle lacks any of ``features``."""
        unknown = [f for f in features if f not in FEATURES]
        missing = [f for f in features if f in FEATURES and not FEATURES[f]]
        if unknown or missing:
            raise ConfigError(f"the {NAME} vehicle has no {', '.join(missing + unknown)} "
                              f"(it has: {', '.join(k for k, v in FEATURES.items() if v)})")

    # model evaluation ---------------------------------------------------------------
    def derivatives(self, state, control) -> np.ndarray:
        """The state derivative (:func:`derivative_terms_rho`)."""
        x, u = self._check(state, control)
        return derivatives(x, u, self._packed)

    def forces(self, state, control) -> Forces:
        x, u = self._check(state, control)
        return Forces(*(float(v) for v in forces(x, u, self._packed)))

    def control_terms(self, state) -> ControlTerms:
        """The control-oriented terms (:data:`CONTROL_TERMS`) at ``state``."""
        x, _ = self._check(state, np.zeros(N_INPUTS))
        return ControlTerms(*(float(v) for v in control_terms(x, self._packed)))

    def step(self, state, control, dt: float, n: int = 1) -> np.ndarray:
        """The state after ``n`` RK4 steps of ``dt`` s with the input held."""
        x, u = self._check(state, control)
        if not (math.isfinite(dt) and dt > 0 and int(n) >= 1):
            raise StateError(f"step needs dt > 0 and n >= 1, got dt={dt}, n={n}")
        f = to_flight(x)
        rk4_steps(f, u, self._packed, float(dt), int(n))
        return from_flight(f)

    def _check(self, state, control):
        x = np.asarray(state, dtype=float)
        u = np.asarray(control, dtype=float)
        if x.shape != (N_STATES,):
            raise StateError(f"state must have shape ({N_STATES},) ({', '.join(STATE_NAMES)}), got {x.shape}")
        if u.shape != (N_INPUTS,):
            raise StateError(f"control must have shape ({N_INPUTS},) ({', '.join(INPUT_NAMES)}), "
                             f"got {u.shape}")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
            raise StateError("state and control must be finite (NaN or inf given)")
        if x[X.V] <= 0.0:
            raise StateError(f"velocity must be positive, got {x[X.V]} ft/s")
        for name in ("alpha", "gamma"):
            if abs(x[X[name]]) > ANGLE_LIMIT:
                raise StateError(f"{name} {math.degrees(x[X[name]]):.1f} deg is outside the model's "
                                 f"domain of +/-{math.degrees(ANGLE_LIMIT):g} deg")
        return np.ascontiguousarray(x), np.ascontiguousarray(u)

    # trim and linearisation ---------------------------------------------------------
    def trim(self, velocity: float | None = None, altitude: float | None = None,
             flight_path_angle: float = 0.0, check_limits: bool = True,
             acceleration: float = 0.0, flight_path_rate: float = 0.0) -> WingedConeTrim:
        """Solve V_dot = ``acceleration``, gamma_dot = ``flight_path_rate``, q_dot = 0
        (q = beta_dot = 0, beta_c = beta) for :data:`TRIM_UNKNOWNS` at (V, h, gamma); the
        published cruise condition, level and steady, by default (a quasi-steady manoeuvre
        point otherwise).  Raises :class:`TrimError` when there is none (within the limits
        if ``check_limits``)."""
        cv, ch = self.cruise
        V = cv if velocity is None else velocity
        h = ch if altitude is None else altitude
        pr = self.params
        for what, v in (("velocity", V), ("altitude", h), ("flight-path angle", flight_path_angle),
                        ("acceleration", acceleration), ("flight-path rate", flight_path_rate)):
            if not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
                raise StateError(f"{what} must be a finite number, got {v!r}")
        if not pr.V_min <= V <= pr.V_max:
            raise StateError(f"velocity {V} ft/s is outside the model's range "
                             f"[{pr.V_min:g}, {pr.V_max:g}] ft/s")
        if not pr.h_min <= h <= pr.h_max:
            raise StateError(f"altitude {h} ft is outside the model's range [{pr.h_min:g}, {pr.h_max:g}] ft")
        if abs(flight_path_angle) > 0.5:
            raise StateError(f"flight-path angle {flight_path_angle} rad is outside +/-0.5 rad")
        V, h, g = float(V), float(h), float(flight_path_angle)
        qS = 0.5 * float(density(h, self._packed)) * V * V * pr.S
        scale = np.array([pr.m / qS, pr.m * V / qS, pr.Iyy / (qS * pr.c_bar)])

        def unpack(z):
            x = np.zeros(N_STATES)
            x[X.V], x[X.gamma], x[X.h] = V, g, h
            x[X.alpha], x[X.beta] = z[0], z[1]
            return x, np.array([z[1], z[2]])

        def residual(z):
            x, u = unpack(z)
            d = derivatives(x, u, self._packed)
            return np.array([d[X.V] - acceleration, d[X.gamma] - flight_path_rate, d[X.q]]) * scale

        with np.errstate(all="ignore"):
            z = optimize.root(residual, np.array([0.03, 0.2, 0.0]), method="hybr",
                              options={"xtol": 1e-14}).x
            for _ in range(3):  # Newton polish, central-difference Jacobian
                J = np.column_stack([(residual(z + e) - residual(z - e)) / 2e-8
                                     for e in np.eye(3) * 1e-8])
                try:
                    z = z - np.linalg.solve(J, residual(z))
                except np.linalg.LinAlgError:
                    break
        res = float(np.max(np.abs(residual(z)))) if np.all(np.isfinite(z)) else math.inf
        if not res <= 1e-10:
            raise TrimError(f"no trim found at V={V:g} ft/s, h={h:g} ft, gamma={g:g} rad "
                            f"(residual {res:.2e})")
        x, u = unpack(z)
        tp = WingedConeTrim(V, h, g, x, u, res)
        if check_limits:
            self._check_limits(tp)
        tp.state.setflags(write=False)
        tp.control.setflags(write=False)
        return tp

    def _check_limits(self, tp: WingedConeTrim) -> None:
        where = f"at V={tp.velocity:g} ft/s, h={tp.altitude:g} ft"
        for name, value, (lo, hi), deg in (
                ("angle of attack", tp.alpha, self.params.alpha_limits, True),
                ("throttle", tp.beta, self.params.beta_c_limits, False),
                ("elevator", tp.delta_e, self.params.delta_e_limits, True)):
            if not lo <= value <= hi:
                f = math.degrees if deg else float
                unit = " deg" if deg else ""
                raise TrimError(f"trim {name} {f(value):.4g}{unit} is outside the limits "
                                f"[{f(lo):g}, {f(hi):g}]{unit} {where}")

    def linearize(self, trim: WingedConeTrim, method: str = "complex") -> WingedConeLinear:
        """A = df/dx, B = df/du at the trim: complex step (``"complex"``, exact to
        round-off; the thrust fit's kink is a branch on the real part) or relative
        central differences (``"central"``)."""
        z0 = np.concatenate([trim.state, trim.control]).astype(float)
        n = N_STATES
        J = np.empty((n, n + N_INPUTS))
        for j in range(n + N_INPUTS):
            dz = max(1.0, abs(z0[j]))
            if method == "complex":
                z = z0.astype(complex)
                z[j] += 1e-30j * dz
                J[:, j] = derivatives(z[:n], z[n:], self._packed).imag / (1e-30 * dz)
            elif method == "central":
                zp, zm = z0.copy(), z0.copy()
                zp[j] += 1e-6 * dz
                zm[j] -= 1e-6 * dz
                J[:, j] = (derivatives(zp[:n], zp[n:], self._packed)
                           - derivatives(zm[:n], zm[n:], self._packed)) / (2e-6 * dz)
            else:
                raise ValueError(f"unknown differentiation method {method!r} (use 'complex' or 'central')")
        return WingedConeLinear(J[:, :n], J[:, n:], trim)


def load(name: str = NAME) -> WingedCone:
    """The packaged vehicle by name (the hook for a registry: only ``"winged_cone"``)."""
    if name != NAME:
        raise ConfigError(f"unknown vehicle {name!r}; this module provides {NAME!r}")
    return WingedCone()
