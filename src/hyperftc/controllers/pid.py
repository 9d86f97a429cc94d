"""The PID baseline (paper Sec. 4), in the same inversion structure as the L1 design.

The paper gives the gains K_phi = [20, 0.1, 0] and K_delta_e = [20, 0, 0.1] (level
flight) and [20, 0, 0] for both (manoeuvre) but not where they act.  A PID from
altitude error straight to the elevator cannot hold this open-loop unstable,
non-minimum-phase vehicle, so the gains act where the L1 controllers have their
adaptive loops:

* velocity: the demanded acceleration a_V = V_r_dot - PID(V - V_r) is inverted
  through the nominal eq. (7), phi = (a_V - V_0) / V_c;
* altitude: the shared guidance chain h -> gamma -> theta gives Q_c (eqs. 25-33), and
  the demanded pitch acceleration a_Q = Q_c_dot - PID(Q - Q_c) is inverted as
  delta_e = (a_Q - Q_0) / Q_c.

So PID differs from L1 only in the element that closes the V and Q loops.
"""

from __future__ import annotations

import dataclasses
import math

from hyperftc.controllers.base import Controller, Guidance, check_fields
from hyperftc.controllers.guidance import altitude_guidance, model_state
from hyperftc.controllers.layout import GL, GL_UNITS, GS, G, declare, entries
from hyperftc.controllers.registry import register, register_configuration
from hyperftc.numerics import kernel
from hyperftc.scenarios.references import R
from hyperftc.vehicle.parameters import X
from hyperftc.vehicle.terms import control_terms

#: parameters after the guidance header: the gains, the derivative filter, the integral limits
PARAMS = declare("PIDParams", ("KP_V", "KI_V", "KD_V", "KP_Q", "KI_Q", "KD_Q", "D_A", "I_MAX_V",
                               "I_MAX_Q"), after=G)
KP_V, KI_V, KD_V, KP_Q, KI_Q, KD_Q, D_A, I_MAX_V, I_MAX_Q = entries(PARAMS)
N_PARAMS = PARAMS.END
#: state after the guidance header: integrals, previous errors, filtered derivatives
STATE = declare("PIDState", ("IV", "IQ", "EV", "EQ", "DV", "DQ", "STARTED"), after=GS)
S_IV, S_IQ, S_EV, S_EQ, S_DV, S_DQ, S_STARTED = entries(STATE)
N_STATE = STATE.END


@register
@dataclasses.dataclass(frozen=True)
class PID(Controller):
    """PID on the velocity and pitch-rate loops (gains [K_P, K_I, K_D]); see module docstring."""

    velocity_gains: tuple[float, float, float] = (20.0, 0.1, 0.0)
    pitch_gains: tuple[float, float, float] = (20.0, 0.0, 0.1)
    derivative_filter: float = 50.0  # rad/s, first-order filter on the derivative term
    integral_limit_V: float = 50.0  # ft/s s
    integral_limit_Q: float = 0.5  # rad
    guidance: Guidance = Guidance()

    name = "pid"
    n_params = N_PARAMS
    n_state = N_STATE
    log_layout = GL
    log_units = GL_UNITS
    #: what a tuner may search (docs/tuning.md): the six gains of the two loops
    tunables = {"guidance.K_theta": (1.0, 5.0),
                "velocity_gains.0": (1.0, 50.0), "velocity_gains.1": (0.0, 10.0),
                "velocity_gains.2": (0.0, 2.0), "pitch_gains.0": (1.0, 100.0),
                "pitch_gains.1": (0.0, 200.0), "pitch_gains.2": (0.0, 1.0)}

    def __post_init__(self):
        from hyperftc.errors import ConfigError

        if isinstance(self.guidance, dict):
            object.__setattr__(self, "guidance", Guidance(**self.guidance))
        check_fields(self, "PID")
        for name in ("derivative_filter", "integral_limit_V", "integral_limit_Q"):
            if getattr(self, name) < 0:
                raise ConfigError(f"PID {name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("velocity_gains", "pitch_gains"):
            g = tuple(float(v) for v in getattr(self, name))
            if len(g) != 3 or not all(math.isfinite(v) and v >= 0 for v in g):
                raise ConfigError(f"PID {name} must be three non-negative numbers [K_P, K_I, K_D]")
            object.__setattr__(self, name, g)

    @classmethod
    def from_config(cls, scenario: str = "cruise", **params) -> "PID":
        """By name, the paper's gains for the scenario (:meth:`paper`), then ``params``."""
        return cls.paper(scenario, **cls.coerce(params))

    @classmethod
    def paper(cls, scenario: str = "cruise", **kw) -> "PID":
        """The paper's gains: [20, 0.1, 0] / [20, 0, 0.1] level, [20, 0, 0] both in the manoeuvre."""
        if scenario == "maneuver":
            kw = {"velocity_gains": (20.0, 0.0, 0.0), "pitch_gains": (20.0, 0.0, 0.0), **kw}
        return cls(**kw)

    def _pack(self, cp, cs, nominal, x0, u0, dt, faults):
        cp[KP_V], cp[KI_V], cp[KD_V] = self.velocity_gains
        cp[KP_Q], cp[KI_Q], cp[KD_Q] = self.pitch_gains
        cp[D_A] = math.exp(-self.derivative_filter * dt)
        cp[I_MAX_V] = self.integral_limit_V
        cp[I_MAX_Q] = self.integral_limit_Q


@kernel(inline=True)
def filtered_derivative(cs, i_e, i_d, e, a, dt, started):
    """First-order-filtered backward difference of the error ``e`` (state in ``cs``)."""
    d = a * cs[i_d] + (1.0 - a) * (e - cs[i_e]) / dt if started else 0.0
    cs[i_d] = d
    cs[i_e] = e
    return d


@kernel(inline=True)
def pid_step(cp, cs, pn, t, x, ref, u_meas, u_out, log):
    """One sample of the PID baseline: writes [phi, delta_e] commands to ``u_out``."""
    dt = cp[G.dt]
    a = cp[D_A]
    started = cs[S_STARTED] > 0.0
    # velocity loop
    e_V = x[X.V] - ref[R.V]
    d_V = filtered_derivative(cs, S_EV, S_DV, e_V, a, dt, started)
    a_V = ref[R.V_dot] - (cp[KP_V] * e_V + cp[KI_V] * cs[S_IV] + cp[KD_V] * d_V)
    xm = model_state(cp, cs, x)
    V0, Vc, Q0, Qc, G0, Ga, de_eq, h_dot = control_terms(xm, u_meas[0], cp[G.de_min],
                                                        cp[G.de_max], pn)
    phi = (a_V - V0) / Vc
    sat_hi = phi >= cp[G.phi_max]
    sat_lo = phi <= cp[G.phi_min]
    phi = min(max(phi, cp[G.phi_min]), cp[G.phi_max])
    # conditional integration (anti-windup): do not integrate further into saturation
    if not ((sat_hi and e_V < 0.0) or (sat_lo and e_V > 0.0)):
        cs[S_IV] = min(max(cs[S_IV] + e_V * dt, -cp[I_MAX_V]), cp[I_MAX_V])
    # altitude: guidance chain then pitch-rate loop
    Q_c, Q_c_dot = altitude_guidance(cp, cs, xm, ref, G0, Ga, h_dot, log)
    e_Q = x[X.Q] - Q_c
    d_Q = filtered_derivative(cs, S_EQ, S_DQ, e_Q, a, dt, started)
    a_Q = Q_c_dot - (cp[KP_Q] * e_Q + cp[KI_Q] * cs[S_IQ] + cp[KD_Q] * d_Q)
    de = (a_Q - Q0) / Qc
    de_hi = de >= cp[G.de_max]
    de_lo = de <= cp[G.de_min]
    de = min(max(de, cp[G.de_min]), cp[G.de_max])
    # integrating moves delta_e by -K_I e_Q dt / Q_c: stop when that pushes into a limit
    push = -e_Q * Qc  # the sign of -e_Q / Q_c
    if not ((de_hi and push > 0.0) or (de_lo and push < 0.0)):
        cs[S_IQ] = min(max(cs[S_IQ] + e_Q * dt, -cp[I_MAX_Q]), cp[I_MAX_Q])
    cs[S_STARTED] = 1.0
    u_out[0] = phi
    u_out[1] = de
    log[GL.a_V] = a_V
    log[GL.a_Q] = a_Q


PID.step = staticmethod(pid_step)  # the kernel the compiled loop samples

#: the PID structure tuned under realistic conditions (docs/tuning.md, docs/compare.md)
register_configuration("pid-tuned", "pid", "pid-tuned.toml")
