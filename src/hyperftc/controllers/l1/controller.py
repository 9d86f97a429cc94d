"""The L1 adaptive fault-tolerant controllers of the paper's Section 3.

Velocity (eqs. 8-15).  With u_V = V_c phi (the thrust acceleration, V_c the nominal
effectiveness of eq. 7) and V_e = V - V_r, the baseline u_bl = V_r_dot - K_V V_e - V_0
gives the error dynamics of eq. (10),

    V_e_dot = -K_V V_e + (u_V - u_bl) + sigma_1 u_V + omega_V,

sigma_1 the relative effectiveness error and omega_V the lumped uncertainty.  The
predictor (eq. 12) copies them with estimates, the estimates follow the projection
law (eq. 13, x_tilde = x_hat - x), and the adaptive control is
zeta_V = D_1(s)[-sigma_hat u_V - omega_hat] (eqs. 14-15), u_V = u_bl + zeta_V.

Altitude (eqs. 25-43).  The shared guidance chain h -> gamma -> theta
(:mod:`hyperftc.controllers.guidance`) gives the pitch-rate command Q_c; with
u_Q = Q_c^nom delta_e and Q_e = Q - Q_c the same L1 element closes the pitch-rate loop
(eqs. 38-43) with sigma_2 = the elevator's effectiveness error -- a loss n gives
sigma_2 = -n -- and omega_Q the rest.

Deviations from the printed equations (docs/control.md): the controls are divided
by the nominal effectiveness (eqs. 9 and 37 assume it is 1); eq. (41) uses the
prediction error, not x_hat_2; the predictor is driven by the measured actuator
position; the adaptive law is discretised consistently with the sample time.
"""

from __future__ import annotations

import dataclasses
import math

from hyperftc.controllers.base import Controller, Guidance, check_fields
from hyperftc.controllers.blocks import (
    LOWPASS2_NCOEF,
    lowpass1_coeff,
    lowpass1_solve,
    lowpass1_step,
    lowpass2_coeffs,
    lowpass2_step,
)
from hyperftc.controllers.guidance import altitude_guidance, model_state
from hyperftc.controllers.l1.blocks import (
    gradient_update_sigma_omega,
    predictor_coeffs,
    predictor_step,
    pwc_gain,
    pwc_update,
)
from hyperftc.controllers.layout import GL, GL_UNITS, GS, G, declare, entries, log_layout
from hyperftc.controllers.registry import register, register_configuration
from hyperftc.errors import ConfigError
from hyperftc.numerics import kernel
from hyperftc.scenarios.references import R
from hyperftc.vehicle.parameters import X
from hyperftc.vehicle.terms import control_terms, thrust_pitch

# --- layout of one scalar L1 loop (parameters) -----------------------------------------
LOOP_PARAMS = declare("L1LoopParams", (
    "K", "P", "EAD", "PHI", "G_SIG", "G_OM", "LO_SIG", "LO_OM", "HI_SIG", "HI_OM", "EPS", "LAW",
    "PWC", "ORDER", "A1", "F11", "F12", "F21", "F22", "G1", "G2", "COMP", "ASIG", "THR", "JUMP",
    "JUMP_N"))
(LP_K, LP_P, LP_EAD, LP_PHI, LP_G_SIG, LP_G_OM, LP_LO_SIG, LP_LO_OM, LP_HI_SIG, LP_HI_OM, LP_EPS,
 LP_LAW, LP_PWC, LP_ORDER, LP_A1, LP_F11, LP_F12, LP_F21, LP_F22, LP_G1, LP_G2, LP_COMP,
 LP_ASIG, LP_THR, LP_JUMP, LP_JUMP_N) = entries(LOOP_PARAMS)
LOOP_P = LOOP_PARAMS.END
# --- layout of one scalar L1 loop (state) ----------------------------------------------
LOOP_STATE = declare("L1LoopState", ("XHAT", "SIG", "OM", "Z", "ZD", "CHI", "UPREV", "SIGF", "UBL",
                                     "GAIN", "JUMP_COUNT"))
(LS_XHAT, LS_SIG, LS_OM, LS_Z, LS_ZD, LS_CHI, LS_UPREV, LS_SIGF, LS_UBL, LS_GAIN,
 LS_JUMP_COUNT) = entries(LOOP_STATE)
LOOP_S = LOOP_STATE.END
# the blocks read these entries as contiguous slices
assert LP_G_OM == LP_G_SIG + 1 and LP_G2 == LP_F11 + LOWPASS2_NCOEF - 1
assert LS_OM == LS_SIG + 1 and LS_ZD == LS_Z + 1

#: the loops' blocks, the known-loss oracle's loss and window, and the share of the
#: elevator's shortfall given to the thrust moment
PARAMS = declare("L1Params", (("velocity", LOOP_P), ("pitch", LOOP_P), "KNOWN_N", "KNOWN_ON",
                              "KNOWN_OFF", "ALLOC"), after=G)
PV, PQ, P_KNOWN_N, P_KNOWN_ON, P_KNOWN_OFF, P_ALLOC = entries(PARAMS)
N_PARAMS = PARAMS.END
STATE = declare("L1State", (("velocity", LOOP_S), ("pitch", LOOP_S)), after=GS)
SV, SQ = entries(STATE)
N_STATE = STATE.END
#: the logged signals: the guidance header, the estimates of both loops, the pitch prediction error
L1_LOG = log_layout("L1Log", ("sigma_V", "omega_V", "sigma_Q", "omega_Q", "x_tilde_Q"), GL)
LOG_UNITS = {**GL_UNITS, "sigma_V": "1", "omega_V": "ft/s^2", "sigma_Q": "1", "omega_Q": "rad/s^2",
             "x_tilde_Q": "rad/s"}

LAWS = {"gradient": 0, "pwc": 1}
COMPENSATION = {"adaptive": 0, "known": 1, "estimated": 2}


@dataclasses.dataclass(frozen=True)
class L1Loop:
    """Design parameters of one scalar L1 loop (eqs. 11-15 / 39-43)."""

    K: float  # desired error-dynamics pole, A_m = -K (1/s)
    bandwidth: float  # D(s) bandwidth, rad/s
    filter_order: int = 1  # 1: w/(s+w); 2: w^2/(s^2+2 zeta w s+w^2)
    filter_damping: float = 0.8
    sigma_bounds: tuple[float, float] = (-0.95, 1.0)  # projection set of sigma_hat
    omega_bounds: tuple[float, float] = (-10.0, 10.0)  # projection set of omega_hat
    gamma_sigma: float = 1.0e4  # adaptation rate of sigma_hat
    gamma_omega: float = 1.0e4  # adaptation rate of omega_hat
    Q: float = 1.0  # Lyapunov weight, P = Q / (2 K)
    eps: float = 0.1  # projection tolerance
    compensator_bandwidth: float = 20.0  # rad/s, filter on sigma_hat for the explicit compensator
    compensator_threshold: float = 0.0  # > 0: event-triggered compensator (jump when |change| > this)
    #: > 0: the continuous compensator's loss detector: when sigma_hat lies more than this
    #: below sigma_bar for ``compensator_jump_samples`` samples in a row, sigma_bar jumps to
    #: sigma_hat (docs/control.md, Sec. 8, "The loss detector")
    compensator_jump: float = 0.0
    compensator_jump_samples: int = 2

    def __post_init__(self):
        check_fields(self, "L1 loop")
        for name in ("K", "bandwidth", "filter_damping", "gamma_sigma", "gamma_omega", "Q", "eps",
                     "compensator_bandwidth"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"L1 loop parameter {name} must be positive, got {v!r}")
        for name in ("compensator_threshold", "compensator_jump"):  # finite: check_fields
            if getattr(self, name) < 0:
                raise ConfigError(f"{name} must be >= 0")
        if not 1 <= self.compensator_jump_samples <= 100:
            raise ConfigError("compensator_jump_samples must be a whole number in [1, 100], "
                              f"got {self.compensator_jump_samples!r}")
        if self.filter_order not in (1, 2):
            raise ConfigError(f"filter_order must be 1 or 2, got {self.filter_order!r}")
        for name in ("sigma_bounds", "omega_bounds"):
            lo, hi = (float(v) for v in getattr(self, name))
            if not lo < hi:
                raise ConfigError(f"L1 {name} must be (low, high) with low < high")
            object.__setattr__(self, name, (lo, hi))
        if self.sigma_bounds[0] <= -1.0:
            raise ConfigError("sigma lower bound must exceed -1 (no effectiveness left)")

    @property
    def P(self) -> float:
        """Solution of A_m' P + P A_m = -Q for A_m = -K: P = Q / (2K)."""
        return self.Q / (2.0 * self.K)

    def pack(self, cp, base, dt, law, comp):
        ead, phi = predictor_coeffs(-self.K, dt)
        cp[base + LP_K] = self.K
        cp[base + LP_P] = self.P
        cp[base + LP_EAD] = ead
        cp[base + LP_PHI] = phi
        cp[base + LP_G_SIG] = self.gamma_sigma
        cp[base + LP_G_OM] = self.gamma_omega
        cp[base + LP_LO_SIG], cp[base + LP_HI_SIG] = self.sigma_bounds
        cp[base + LP_LO_OM], cp[base + LP_HI_OM] = self.omega_bounds
        cp[base + LP_EPS] = self.eps
        cp[base + LP_LAW] = law
        cp[base + LP_PWC] = pwc_gain(-self.K, dt)
        cp[base + LP_ORDER] = self.filter_order
        cp[base + LP_A1] = lowpass1_coeff(self.bandwidth, dt)
        cp[base + LP_F11:base + LP_F11 + LOWPASS2_NCOEF] = lowpass2_coeffs(
            self.bandwidth, self.filter_damping, dt)
        cp[base + LP_COMP] = comp
        cp[base + LP_ASIG] = lowpass1_coeff(self.compensator_bandwidth, dt)
        cp[base + LP_THR] = self.compensator_threshold
        cp[base + LP_JUMP] = self.compensator_jump
        cp[base + LP_JUMP_N] = self.compensator_jump_samples


@register
@dataclasses.dataclass(frozen=True)
class L1(Controller):
    """L1 adaptive velocity controller and backstepping + L1 altitude controller (Sec. 3).

    ``law``: ``"gradient"`` (eqs. 13/41, normalised discrete step) or ``"pwc"``
    (piecewise-constant law, lumped estimate).  ``compensation`` selects the fault-
    tolerance mechanism of Sec. 2.2: ``"adaptive"`` (method 1: the estimates absorb
    the loss through D(s)), ``"estimated"`` (method 2: an explicit compensator divides
    the ideal control by the estimated effectiveness 1 + sigma_hat) or ``"known"``
    (method 2 with the true loss given to the controller: an oracle for comparison).
    ``compensation`` acts on the elevator (pitch) loop, the faulty actuator of the paper;
    ``velocity_compensation`` on the phi loop (default method 1: a fast explicit phi
    compensator modulates thrust at the first elastic frequency and destabilises it).
    """

    velocity: L1Loop = L1Loop(K=1.0, bandwidth=3.0, sigma_bounds=(-0.9, 1.0),
                              omega_bounds=(-50.0, 50.0), gamma_sigma=2.0e2, gamma_omega=2.0e3)
    pitch: L1Loop = L1Loop(K=10.0, bandwidth=8.0, sigma_bounds=(-0.95, 0.5),
                           omega_bounds=(-20.0, 20.0), gamma_sigma=5.0e5, gamma_omega=5.0e4,
                           compensator_threshold=0.05)
    law: str = "gradient"
    compensation: str = "estimated"  # pitch (elevator) loop
    velocity_compensation: str = "adaptive"  # velocity (phi) loop
    #: share of the pitch demand the saturated elevator cannot deliver that is asked of the
    #: thrust moment z_T T through phi (0: elevator only, the paper's; docs/control.md, Sec. 8)
    thrust_allocation: float = 0.0
    #: the known-loss oracle (``compensation="known"``) learns the loss ``known_latency`` s
    #: after its onset (until then it flies uncompensated, its adaptive channel acting) and
    #: is told ``known_scale`` times it: what an estimator must achieve, measured
    #: (docs/control.md, Sec. 8, "The identification budget")
    known_latency: float = 0.0
    known_scale: float = 1.0
    guidance: Guidance = Guidance()

    #: what a tuner may search (docs/tuning.md): the loops' poles, filters, compensator, rates
    tunables = {"pitch.K": (5.0, 30.0), "pitch.bandwidth": (1.0, 20.0),
                "pitch.compensator_bandwidth": (1.0, 20.0), "pitch.gamma_sigma": (1.0e2, 1.0e7, "log"),
                "velocity.K": (0.3, 3.0), "velocity.bandwidth": (0.5, 10.0),
                "thrust_allocation": (0.0, 1.0), "guidance.K_theta": (1.0, 5.0)}
    #: the adaptation rates (docs/margins.md, "Delay margin against the adaptation rate"); the
    #: ``pwc`` law has none: its rate is set by the sample time
    adaptation_rates = ("velocity.gamma_sigma", "velocity.gamma_omega", "pitch.gamma_sigma",
                        "pitch.gamma_omega")
    name = "l1-paper"  # the class defaults are the paper's design; "l1" is the redesign (l1.toml)
    n_params = N_PARAMS
    n_state = N_STATE
    log_layout = L1_LOG
    log_units = LOG_UNITS

    def __post_init__(self):
        for name in ("velocity", "pitch"):
            v = getattr(self, name)
            if isinstance(v, dict):
                object.__setattr__(self, name, dataclasses.replace(getattr(L1(), name), **v))
        if isinstance(self.guidance, dict):
            object.__setattr__(self, "guidance", Guidance(**self.guidance))
        check_fields(self, "L1")
        if self.law not in LAWS:
            raise ConfigError(f"unknown L1 adaptation law {self.law!r}; choose from {', '.join(LAWS)}")
        for name in ("compensation", "velocity_compensation"):
            if getattr(self, name) not in COMPENSATION:
                raise ConfigError(f"unknown L1 {name} {getattr(self, name)!r}; "
                                  f"choose from {', '.join(COMPENSATION)}")
        a = self.thrust_allocation
        if isinstance(a, bool) or not isinstance(a, (int, float)) or not 0.0 <= a <= 1.0:
            raise ConfigError(f"thrust_allocation must be a number in [0, 1], got {a!r}")
        if self.known_latency < 0.0:  # both finite numbers: check_fields
            raise ConfigError(f"known_latency must be >= 0, got {self.known_latency!r}")
        if self.known_scale <= 0.0:
            raise ConfigError(f"known_scale must be > 0, got {self.known_scale!r}")
        if self.velocity_compensation == "known":
            raise ConfigError("velocity_compensation='known' is not supported (no phi-loss oracle)")

    def _pack(self, cp, cs, nominal, x0, u0, dt, faults):
        law = LAWS[self.law]
        comp = COMPENSATION[self.compensation]
        self.velocity.pack(cp, PV, dt, law, COMPENSATION[self.velocity_compensation])
        self.pitch.pack(cp, PQ, dt, law, comp)
        cp[P_KNOWN_N], cp[P_KNOWN_ON], cp[P_KNOWN_OFF] = 0.0, math.inf, math.inf
        cp[P_ALLOC] = self.thrust_allocation
        if comp == 1:
            losses = [f for f in faults if f.kind == "loss" and f.channel == "elevator"]
            if len(losses) > 1:
                raise ConfigError("compensation='known' supports one elevator loss fault")
            if losses:
                f = losses[0]
                cp[P_KNOWN_N] = f.value * self.known_scale
                cp[P_KNOWN_ON] = f.onset + self.known_latency
                cp[P_KNOWN_OFF] = math.inf if f.end is None else f.end
        lo, hi = nominal.params.delta_e_limits
        V0, Vc, Q0, Qc, G0, Ga, de_eq, _ = control_terms(x0, u0[0], lo, hi, nominal.packed)
        cs[SV + LS_UPREV] = Vc * u0[0]
        cs[SQ + LS_UPREV] = Qc * u0[1]


@kernel(inline=True)
def l1_loop(cp, b, cs, s, e, u_bl, eff_div):
    """One sample of a scalar L1 loop (eqs. 12-15 / 40-43); returns the total control u.

    ``e`` is the measured error state, ``u_bl`` the baseline control; the previous
    applied control is in the state.  Order: prediction error, adaptation, control,
    (the predictor is propagated by :func:`l1_propagate` once the applied control is known).
    """
    x_tilde = cs[s + LS_XHAT] - e
    if cp[b + LP_LAW] == 0.0:
        # eq. (13)/(41): theta = [sigma, omega], regressor = [u, 1]
        cs[s + LS_SIG], cs[s + LS_OM] = gradient_update_sigma_omega(
            cs[s + LS_SIG], cs[s + LS_OM], cs[s + LS_UPREV], x_tilde, cp[b + LP_P],
            cp[b + LP_G_SIG], cp[b + LP_G_OM], cp[G.dt], cp[b + LP_PHI], cp[b + LP_LO_SIG],
            cp[b + LP_HI_SIG], cp[b + LP_LO_OM], cp[b + LP_HI_OM], cp[b + LP_EPS])
    else:
        cs[s + LS_SIG] = 0.0
        cs[s + LS_OM] = pwc_update(x_tilde, cp[b + LP_PWC], cp[b + LP_LO_OM], cp[b + LP_HI_OM])
    sig = cs[s + LS_SIG]
    om = cs[s + LS_OM]
    comp = cp[b + LP_COMP]
    # Method 2 (explicit compensator): the control is divided by 1 + sigma_bar, sigma_bar a
    # filtered or event-triggered copy of sigma_hat; the filtered channel keeps the residual.
    sig_bar = 0.0
    if comp == 2.0:
        thr = cp[b + LP_THR]
        if thr > 0.0:
            if abs(sig - cs[s + LS_SIGF]) > thr:
                cs[s + LS_SIGF] = sig
        else:
            cs[s + LS_SIGF] = lowpass1_step(cs[s + LS_SIGF], sig, cp[b + LP_ASIG])
            if cp[b + LP_JUMP] > 0.0:
                loss_detector(cp, b, cs, s, sig)
        sig_bar = cs[s + LS_SIGF]
    inv_eff = 1.0 / (1.0 + sig_bar)
    sig_f = (sig - sig_bar) * inv_eff
    # eqs. (14)-(15): zeta = D(s) chi, chi = -sig_f u - om with u = u_bl + zeta
    if cp[b + LP_ORDER] == 1.0:
        # first order: chi depends on this sample's zeta, solved for it
        z = lowpass1_solve(cs[s + LS_Z], -sig_f * u_bl - om, -sig_f, cp[b + LP_A1])
        cs[s + LS_Z] = z
    else:
        # second order: driven by the chi of the previous sample
        z = lowpass2_step(cs[s + LS_Z:s + LS_ZD + 1], cs[s + LS_CHI],
                          cp[b + LP_F11:b + LP_F11 + LOWPASS2_NCOEF])
        cs[s + LS_CHI] = -sig_f * (u_bl + z) - om
    u = u_bl + z
    if comp == 2.0:
        u = u * inv_eff
    elif comp == 1.0:
        u = u / eff_div
    return u


@kernel(inline=True)
def loss_detector(cp, b, cs, s, sig):
    """The continuous compensator's loss detector: sigma_hat more than the threshold below
    the filtered sigma_bar for the given number of samples in a row is a loss, and
    sigma_bar jumps to sigma_hat (a step loss is seen within samples; the 4 rad/s filter
    alone answers it in a quarter of a second)."""
    if sig - cs[s + LS_SIGF] < -cp[b + LP_JUMP]:
        cs[s + LS_JUMP_COUNT] += 1.0
    else:
        cs[s + LS_JUMP_COUNT] = 0.0
    if cs[s + LS_JUMP_COUNT] >= cp[b + LP_JUMP_N]:
        cs[s + LS_SIGF] = sig
        cs[s + LS_JUMP_COUNT] = 0.0


@kernel(inline=True)
def l1_propagate(cp, b, cs, s, position):
    """Predictor over the last sample, eq. (12)/(40):
    x_hat_dot = -K x_hat + (u - u_bl) + sigma_hat u + omega_hat.

    ``u`` is what the actuator really did: its measured ``position`` over the sample times
    the effectiveness gain stored with that sample's ``u_bl`` (so limits, rate limits,
    stuck or drifting actuators reach the estimator; only the hidden loss does not).
    """
    g = cs[s + LS_GAIN]
    if g == 0.0:  # no sample yet
        return
    u_applied = g * position
    forcing = (u_applied - cs[s + LS_UBL]) + cs[s + LS_SIG] * u_applied + cs[s + LS_OM]
    cs[s + LS_XHAT] = predictor_step(cs[s + LS_XHAT], cp[b + LP_EAD], cp[b + LP_PHI], forcing)
    cs[s + LS_UPREV] = u_applied


@kernel(inline=True)
def l1_step(cp, cs, pn, t, x, ref, u_meas, u_out, log):
    """One sample of both L1 controllers: writes [phi, delta_e] commands to ``u_out``."""
    # the predictors first catch up with what the actuators did over the last sample
    l1_propagate(cp, PV, cs, SV, u_meas[0])
    l1_propagate(cp, PQ, cs, SQ, u_meas[1])
    # --- velocity (eqs. 8-15)
    V_e = x[X.V] - ref[R.V]
    xm = model_state(cp, cs, x)
    V0, Vc, Q0, Qc, G0, Ga, de_eq, h_dot = control_terms(xm, u_meas[0], cp[G.de_min],
                                                        cp[G.de_max], pn)
    u_bl_V = ref[R.V_dot] - cp[PV + LP_K] * V_e - V0
    uV = l1_loop(cp, PV, cs, SV, V_e, u_bl_V, 1.0)
    phi = min(max(uV / Vc, cp[G.phi_min]), cp[G.phi_max])
    # --- altitude (eqs. 25-43)
    Q_c, Q_c_dot = altitude_guidance(cp, cs, xm, ref, G0, Ga, h_dot, log)
    Q_e = x[X.Q] - Q_c
    u_bl_Q = Q_c_dot - cp[PQ + LP_K] * Q_e - Q0
    eff = 1.0
    if cp[P_KNOWN_ON] <= t < cp[P_KNOWN_OFF]:
        eff = max(1.0 - cp[P_KNOWN_N], 0.05)
    uQ = l1_loop(cp, PQ, cs, SQ, Q_e, u_bl_Q, eff)
    de_des = uQ / Qc
    de = min(max(de_des, cp[G.de_min]), cp[G.de_max])
    if cp[P_ALLOC] > 0.0 and de != de_des:
        phi = thrust_share(cp, cs, xm, pn, phi, (de_des - de) * Qc, eff)
    # kept for the predictors' next step; with the known-loss compensator the predictor
    # models the compensated (effective) input
    cs[SV + LS_UBL] = u_bl_V
    cs[SV + LS_GAIN] = Vc
    cs[SQ + LS_UBL] = u_bl_Q
    cs[SQ + LS_GAIN] = Qc * eff
    u_out[0] = phi
    u_out[1] = de
    log[GL.a_V] = uV
    log[GL.a_Q] = uQ
    log[L1_LOG.sigma_V] = cs[SV + LS_SIG]
    log[L1_LOG.omega_V] = cs[SV + LS_OM]
    log[L1_LOG.sigma_Q] = cs[SQ + LS_SIG]
    log[L1_LOG.omega_Q] = cs[SQ + LS_OM]
    log[L1_LOG.x_tilde_Q] = cs[SQ + LS_XHAT] - Q_e


@kernel(inline=True)
def thrust_share(cp, cs, xm, pn, phi, shortfall, eff):
    """phi with the pitch acceleration the saturated elevator cannot deliver asked of the
    thrust moment (M includes z_T T, eq. 2): ``shortfall`` is (delta_e demanded - delta_e
    available) Q_c in the nominal model's units, scaled back to the real effectiveness
    (1 + sigma_bar, or the known loss) and divided by dQ_dot/dphi of the control-oriented
    model (eq. 7) at the measured state."""
    Q_phi = thrust_pitch(xm, pn)
    if Q_phi == 0.0:
        return phi
    comp = cp[PQ + LP_COMP]
    g = eff
    if comp == 2.0:
        g = 1.0 + cs[SQ + LS_SIGF]
    elif comp == 0.0:
        g = 1.0
    dphi = cp[P_ALLOC] * shortfall * g / Q_phi
    return min(max(phi + dphi, cp[G.phi_min]), cp[G.phi_max])


L1.step = staticmethod(l1_step)  # the kernel the compiled loop samples

#: The redesigned L1 (docs/control.md, "The redesigned L1 (l1)"): the same class and kernel
#: with the parameters of hyperftc/data/controllers/l1.toml.
register_configuration("l1", "l1-paper", "l1.toml")
