"""Model-reference adaptive control (MRAC) on the velocity and pitch-rate loops.

Lavretsky & Wise, "Robust and Adaptive Control with Aerospace Applications", Springer
2013, ch. 9-11: direct state-feedback MRAC with the projection operator.  The same
guidance structure, reference model and projection as the L1 design (docs/controllers.md).

Each scalar loop (velocity: x = V, u = V_c phi; pitch: x = Q, u = Q_c delta_e, eq. 7 and
the control-oriented model) has the error e = x - x_r (x_r = V_r, resp. the guidance
command Q_c) and the plant, with an unknown effectiveness lambda > 0 (a loss n gives
lambda = 1 - n) and an unknown disturbance d,

    e_dot = -K e + lambda (u - u_ideal),      u_ideal = k* u_bl + theta*,
    u_bl = x_r_dot - K e - x_0 (the nominal inversion, as L1's baseline),
    k* = 1/lambda,  theta* = -d/lambda.

The reference model is L1's desired error dynamics e_dot = -K e (A_m = -K).  The control
is u = k_hat u_bl + theta_hat, with the Lyapunov-based laws (regressor w = [u_bl, 1],
P = Q/(2K) solving A_m P + P A_m = -Q, sgn(lambda) = +1 known)

    d/dt [k_hat, theta_hat] = Gamma Proj([k_hat, theta_hat], -e P w sgn(lambda)),

which make V = P e^2 + |lambda| tilde_theta' Gamma^-1 tilde_theta non-increasing
(V_dot = -Q e^2) while the estimates stay in their projection sets.  The laws are
discretised as L1's (:func:`~hyperftc.controllers.l1.blocks.gradient_norm`): forward
Euler with the step normalised by 1 + s, s = Ts P phi sum_j gamma_j w_j^2 (phi =
(1 - e^(-K Ts))/K the effect of a held input on the error after one sample), so that a
parameter step never changes the next error by more than the error itself; for
Ts gamma small it is forward Euler of the continuous law.

Closed-loop reference model (CRM; Lavretsky & Wise 2013, Sec. 9.7 and ch. 11; Gibson,
Annaswamy & Lavretsky, "On adaptive control with closed-loop reference models: transients,
oscillations, and peaking", IEEE Access 1, 2013).  The reference model above is x_m = x_r,
the command followed with the pole -K.  With the gain L >= 0 of each loop it is driven by
the tracking error as well,

    x_m_dot = x_r_dot - K (x_m - x_r) + L (x - x_m),

so that it follows the plant; in the deviation z = x_m - x_r (z(0) = 0),
z_dot = -(K + L) z + L e, discretised exactly (ZOH, :func:`~hyperftc.controllers.blocks.
lowpass1_step` with w = K + L and input L e/(K + L)).  The control law is unchanged;
the laws adapt on the model error e_m = x - x_m = e - z, whose dynamics are
e_m_dot = -(K + L) e_m + lambda tilde_theta' w, so P = Q/(2 (K + L)) and the step
normalisation uses the pole K + L.  L = 0 is the MRAC above, bit for bit
(:class:`ClosedLoopMRAC`, ``mrac-crm``, sets L > 0).
"""

from __future__ import annotations

import dataclasses
import math

from hyperftc.controllers.base import Controller, Guidance, check_fields
from hyperftc.controllers.blocks import lowpass1_coeff, lowpass1_step
from hyperftc.controllers.guidance import altitude_guidance, model_state
from hyperftc.controllers.l1.blocks import gradient_norm, predictor_coeffs, projected_step
from hyperftc.controllers.layout import GL, GL_UNITS, GS, G, declare, entries, log_layout
from hyperftc.controllers.registry import register, register_configuration
from hyperftc.errors import ConfigError
from hyperftc.numerics import kernel
from hyperftc.scenarios.references import R
from hyperftc.vehicle.parameters import X
from hyperftc.vehicle.terms import control_terms

# --- one scalar MRAC loop: parameters, then state --------------------------------------
# (MP_AZ, MP_GZ: the CRM deviation's pole exp(-(K + L) Ts) and input gain L/(K + L))
LOOP_PARAMS = declare("MRACLoopParams", ("K", "P", "PHI", "G_K", "G_TH", "LO_K", "HI_K", "LO_TH",
                                         "HI_TH", "EPS", "AZ", "GZ"))
(MP_K, MP_P, MP_PHI, MP_G_K, MP_G_TH, MP_LO_K, MP_HI_K, MP_LO_TH, MP_HI_TH, MP_EPS,
 MP_AZ, MP_GZ) = entries(LOOP_PARAMS)
LOOP_P = LOOP_PARAMS.END
LOOP_STATE = declare("MRACLoopState", ("K", "TH", "Z"))  # estimates, then the CRM deviation z = x_m - x_r
MS_K, MS_TH, MS_Z = entries(LOOP_STATE)
LOOP_S = LOOP_STATE.END

PARAMS = declare("MRACParams", (("velocity", LOOP_P), ("pitch", LOOP_P)), after=G)
PV, PQ = entries(PARAMS)
N_PARAMS = PARAMS.END
STATE = declare("MRACState", (("velocity", LOOP_S), ("pitch", LOOP_S)), after=GS)
SV, SQ = entries(STATE)
N_STATE = STATE.END
#: the logged signals: the guidance header, then the loops' equivalent loss and disturbance
#: estimates (sigma = 1/k_hat - 1, omega = -theta_hat/k_hat), and with a closed-loop reference
#: model the pitch loop's model error
MRAC_LOG = log_layout("MRACLog", ("sigma_V", "omega_V", "sigma_Q", "omega_Q"), GL)
MRAC_CRM_LOG = log_layout("MRACCRMLog", ("sigma_V", "omega_V", "sigma_Q", "omega_Q", "x_tilde_Q"), GL)
LOG_UNITS = {**GL_UNITS, "sigma_V": "1", "omega_V": "ft/s^2", "sigma_Q": "1", "omega_Q": "rad/s^2",
             "x_tilde_Q": "rad/s"}


@dataclasses.dataclass(frozen=True)
class MRACLoop:
    """Design parameters of one scalar MRAC loop (see the module docstring)."""

    K: float  # reference-model pole, A_m = -K (1/s), as the L1 loop
    gamma_k: float = 1.0e3  # adaptation rate of k_hat
    gamma_theta: float = 1.0e3  # adaptation rate of theta_hat
    k_bounds: tuple[float, float] = (0.5, 10.0)  # projection set of k_hat (1/effectiveness)
    theta_bounds: tuple[float, float] = (-20.0, 20.0)  # projection set of theta_hat
    Q: float = 1.0  # Lyapunov weight, P = Q / (2 (K + L))
    eps: float = 0.1  # projection tolerance
    L: float = 0.0  # closed-loop reference model gain (1/s); 0: the open-loop reference model

    def __post_init__(self):
        check_fields(self, "MRAC loop")  # types first: a bool is not a number, bounds are pairs
        for name in ("K", "gamma_k", "gamma_theta", "Q", "eps"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"MRAC loop parameter {name} must be positive, got {v!r}")
        if not self.L >= 0:
            raise ConfigError(f"MRAC loop parameter L must be >= 0, got {self.L!r}")
        for name in ("k_bounds", "theta_bounds"):
            lo, hi = (float(v) for v in getattr(self, name))
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ConfigError(f"MRAC {name} must be (low, high) with low < high")
            object.__setattr__(self, name, (lo, hi))
        if self.k_bounds[0] <= 0.0:
            raise ConfigError("MRAC k_bounds must be positive (the effectiveness sign is known)")
        if not (self.k_bounds[0] <= 1.0 <= self.k_bounds[1]) or \
                not (self.theta_bounds[0] <= 0.0 <= self.theta_bounds[1]):
            raise ConfigError("MRAC projection sets must contain the nominal k = 1, theta = 0")

    @property
    def P(self) -> float:
        """Solution of A' P + P A = -Q for the model error's A = -(K + L): P = Q / (2 (K + L))."""
        return self.Q / (2.0 * (self.K + self.L))

    def pack(self, cp, base, dt):
        cp[base + MP_K] = self.K
        cp[base + MP_P] = self.P
        cp[base + MP_PHI] = predictor_coeffs(-(self.K + self.L), dt)[1]
        cp[base + MP_AZ] = lowpass1_coeff(self.K + self.L, dt)
        cp[base + MP_GZ] = self.L / (self.K + self.L)
        cp[base + MP_G_K] = self.gamma_k
        cp[base + MP_G_TH] = self.gamma_theta
        cp[base + MP_LO_K], cp[base + MP_HI_K] = self.k_bounds
        cp[base + MP_LO_TH], cp[base + MP_HI_TH] = self.theta_bounds
        cp[base + MP_EPS] = self.eps


@register
@dataclasses.dataclass(frozen=True)
class MRAC(Controller):
    """Direct MRAC with projection on V and Q (Lavretsky & Wise 2013); see the module docstring."""

    # rates: the linearised (e, theta_tilde) pair damped at zeta ~ 0.7 at the cruise trim,
    # sum_j gamma_j w_j^2 = K^3, split equally between k_hat and theta_hat (docs/controllers.md)
    velocity: MRACLoop = MRACLoop(K=1.0, gamma_k=1.25e-2, gamma_theta=0.5,
                                  k_bounds=(0.5, 10.0), theta_bounds=(-50.0, 50.0))
    pitch: MRACLoop = MRACLoop(K=10.0, gamma_k=200.0, gamma_theta=500.0,
                               k_bounds=(0.5, 20.0), theta_bounds=(-20.0, 20.0))
    guidance: Guidance = Guidance()

    #: the adaptation rates (docs/margins.md, "Delay margin against the adaptation rate")
    adaptation_rates = ("velocity.gamma_k", "velocity.gamma_theta", "pitch.gamma_k", "pitch.gamma_theta")
    name = "mrac"
    n_params = N_PARAMS
    n_state = N_STATE
    log_layout = MRAC_LOG
    log_units = LOG_UNITS
    # rates span about three decades either side of the defaults (search them on a log scale)
    tunables = {"guidance.K_theta": (1.0, 5.0),
                "velocity.K": (0.2, 5.0), "velocity.gamma_k": (1.0e-5, 10.0, "log"),
                "velocity.gamma_theta": (1.0e-3, 1.0e3, "log"), "pitch.K": (2.0, 40.0),
                "pitch.gamma_k": (0.1, 1.0e5, "log"), "pitch.gamma_theta": (0.1, 1.0e5, "log")}

    def __post_init__(self):
        for name in ("velocity", "pitch"):
            v = getattr(self, name)
            if isinstance(v, dict):
                object.__setattr__(self, name, dataclasses.replace(getattr(type(self)(), name), **v))
        if isinstance(self.guidance, dict):
            object.__setattr__(self, "guidance", Guidance(**self.guidance))
        check_fields(self, "MRAC")

    def _pack(self, cp, cs, nominal, x0, u0, dt, faults):
        self.velocity.pack(cp, PV, dt)
        self.pitch.pack(cp, PQ, dt)
        for s in (SV, SQ):
            cs[s + MS_K] = 1.0
            cs[s + MS_TH] = 0.0
            cs[s + MS_Z] = 0.0


@kernel(inline=True)
def mrac_update(theta, w, e, P, sgn_b, lo, hi, eps, step):
    """One parameter of the MRAC law theta_dot = gamma Proj(theta, -e P w sgn(b)) over a
    sample: clamp(theta + step Proj(theta, -e P w sgn(b)), lo, hi), step = Ts gamma
    (times :func:`~hyperftc.controllers.l1.blocks.gradient_norm` for the normalised step)."""
    return projected_step(theta, -e * P * w * sgn_b, lo, hi, eps, step)


@kernel(inline=True)
def mrac_loop(cp, b, cs, s, e, u_bl):
    """One sample of a scalar MRAC loop, ``e = x - x_r``: adapt on the model error now,
    e_m = e - z (z = x_m - x_r, 0 without CRM), then u = k_hat u_bl + theta_hat; then
    the CRM deviation z over the sample (module docstring)."""
    Ts = cp[G.dt]
    P = cp[b + MP_P]
    g_k = cp[b + MP_G_K]
    g_th = cp[b + MP_G_TH]
    eps = cp[b + MP_EPS]
    e_m = e - cs[s + MS_Z]
    norm = gradient_norm(g_k * u_bl * u_bl + g_th, P, Ts, cp[b + MP_PHI])
    k = mrac_update(cs[s + MS_K], u_bl, e_m, P, 1.0, cp[b + MP_LO_K], cp[b + MP_HI_K], eps,
                    Ts * g_k * norm)
    th = mrac_update(cs[s + MS_TH], 1.0, e_m, P, 1.0, cp[b + MP_LO_TH], cp[b + MP_HI_TH], eps,
                     Ts * g_th * norm)
    cs[s + MS_K] = k
    cs[s + MS_TH] = th
    cs[s + MS_Z] = lowpass1_step(cs[s + MS_Z], cp[b + MP_GZ] * e, cp[b + MP_AZ])
    return k * u_bl + th


@kernel(inline=True)
def mrac_step(cp, cs, pn, t, x, ref, u_meas, u_out, log):
    """One sample of both MRAC loops: writes [phi, delta_e] commands to ``u_out``."""
    xm = model_state(cp, cs, x)
    V0, Vc, Q0, Qc, G0, Ga, de_eq, h_dot = control_terms(xm, u_meas[0], cp[G.de_min],
                                                        cp[G.de_max], pn)
    # velocity: u_V = V_c phi
    e_V = x[X.V] - ref[R.V]
    u_bl_V = ref[R.V_dot] - cp[PV + MP_K] * e_V - V0
    uV = mrac_loop(cp, PV, cs, SV, e_V, u_bl_V)
    u_out[0] = min(max(uV / Vc, cp[G.phi_min]), cp[G.phi_max])
    # pitch rate: u_Q = Q_c delta_e, the guidance chain's command
    Q_c, Q_c_dot = altitude_guidance(cp, cs, xm, ref, G0, Ga, h_dot, log)
    e_Q = x[X.Q] - Q_c
    u_bl_Q = Q_c_dot - cp[PQ + MP_K] * e_Q - Q0
    log[MRAC_CRM_LOG.x_tilde_Q] = e_Q - cs[SQ + MS_Z]  # the pitch loop's model error x - x_m (rad/s)
    uQ = mrac_loop(cp, PQ, cs, SQ, e_Q, u_bl_Q)
    u_out[1] = min(max(uQ / Qc, cp[G.de_min]), cp[G.de_max])
    log[GL.a_V] = uV
    log[GL.a_Q] = uQ
    # the estimates as L1 reports them: effectiveness error 1/k - 1, disturbance -theta/k
    log[MRAC_LOG.sigma_V] = 1.0 / cs[SV + MS_K] - 1.0
    log[MRAC_LOG.omega_V] = -cs[SV + MS_TH] / cs[SV + MS_K]
    log[MRAC_LOG.sigma_Q] = 1.0 / cs[SQ + MS_K] - 1.0
    log[MRAC_LOG.omega_Q] = -cs[SQ + MS_TH] / cs[SQ + MS_K]


MRAC.step = staticmethod(mrac_step)  # the kernel the compiled loop samples


@register
@dataclasses.dataclass(frozen=True)
class ClosedLoopMRAC(MRAC):
    """MRAC with a closed-loop reference model on both loops (module docstring), L = 2 K.

    The rates keep MRAC's rule for the model error's pole K + L (damping ~0.7 of the
    linearised (e_m, tilde_theta) pair, sum_j gamma_j w_j^2 ~ (K + L)^3, split as MRAC's):
    MRAC's rates times ((K + L)/K)^3 = 27.
    """

    velocity: MRACLoop = MRACLoop(K=1.0, gamma_k=0.3375, gamma_theta=13.5,
                                  k_bounds=(0.5, 10.0), theta_bounds=(-50.0, 50.0), L=2.0)
    pitch: MRACLoop = MRACLoop(K=10.0, gamma_k=5.4e3, gamma_theta=1.35e4,
                               k_bounds=(0.5, 20.0), theta_bounds=(-20.0, 20.0), L=20.0)

    name = "mrac-crm"
    log_layout = MRAC_CRM_LOG
    tunables = {**MRAC.tunables, "velocity.L": (0.0, 10.0), "pitch.L": (0.0, 100.0)}

#: mrac tuned under realistic conditions with the tuner's shared budget (docs/tuning.md, docs/compare.md)
register_configuration("mrac-tuned", "mrac", "mrac-tuned.toml")
#: mrac-crm tuned the same way (docs/tuning.md, docs/compare.md)
register_configuration("mrac-crm-tuned", "mrac-crm", "mrac-crm-tuned.toml")
