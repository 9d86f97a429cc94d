"""Incremental nonlinear dynamic inversion (INDI) on the velocity and pitch-rate loops.

Sieberling, Chu & Mulder, "Robust flight control using incremental nonlinear dynamic
inversion and angular acceleration prediction", JGCD 33(6), 2010; Smeur, Chu & de Croon,
"Adaptive incremental nonlinear dynamic inversion for attitude control of micro air
vehicles", JGCD 39(3), 2016.  The same guidance structure as the PID and L1 designs
(docs/controllers.md): only the element that closes the V and Q loops differs.

Pitch.  With Q_dot = Q_0(x) + Q_c delta_e (eq. 7 and the control-oriented model), the
increment law replaces the modelled moment Q_0 by the *measured* acceleration:

    delta_e = delta_e_0 + (nu_Q - Q_dot_0) / Q_c,     nu_Q = Q_c_dot - K_Q (Q - Q_c),

delta_e_0 the measured elevator position and Q_dot_0 the measured pitch acceleration,
both through the same filter H so that they belong to the same instant: Q_dot_0 =
H[(Q_k - Q_(k-1))/dt] (the backward difference is the mean acceleration over the last
sample, during which the measured position was held) and delta_e_0 = H[delta_e_meas].
H is linear, so the law is delta_e = (nu_Q - H[Q_dot - Q_c delta_e])/Q_c: the inversion
of eq. (7) with the moment taken from the sensors, filtered, instead of from the model;
only the effectiveness Q_c comes from the model.  Velocity: the same with
V_dot = V_0 + V_c phi, nu_V = V_r_dot - K_V (V - V_r).

H is (w/(s + w))^order, order 0 (no filter), 1 or 2, a cascade of the exact-ZOH
first-order blocks of :mod:`hyperftc.controllers.l1.blocks`.

Options (defaults: the law above, bit for bit; :class:`SynchronisedINDI` turns them on):

* ``position_sync = "mean"``: the backward difference is the mean acceleration over the
  last sample, centred half a sample back; the position gets the same half-sample delay,
  (u_k + u_(k-1))/2, so that both signals pass the same filter *and* the same delay
  (Steffensen, Steinert, Mbikayi, Raab, Angelov & Holzapfel, "Filter and sensor delay
  synchronization in incremental flight control laws", Aerospace Systems 2023);
* ``position = "model"``: delta_e_0 from a model of the elevator driven by the commands,
  the command delayed by ``actuator_delay`` then the second-order actuator
  (``actuator_wn``, ``actuator_zeta``; exact ZOH, :func:`~hyperftc.controllers.blocks.
  lowpass2_step`), instead of the position sensor (Smeur, Chu & de Croon 2016, who model
  the actuator for want of a sensor);
* ``prediction_horizon = T > 0``: nu_Q feeds back the pitch rate predicted T ahead, when
  the command now starts to act, with INDI's own incremental model and the same actuator
  model: Q_pred = Q + sum_j dt (Q_dot_0 + Q_c (u_j - delta_e_0)), u_j the model's positions
  over the horizon (the commands already in the delay line, then the last one held): the
  actuator model in the control law where the actuator and delay are slow against the
  loop (Steffensen, Steinert & Smeur, JGCD, doi 10.2514/1.G007079; a Smith predictor on
  the sensed, not the modelled, moment).  ``prediction = "commanded"`` drops the sensed
  acceleration: Q_pred = Q + sum_j dt Q_c (u_j - u_model), the effect of the increments
  still in the delay line and the actuator, a Smith predictor on the increments (Smith,
  "Closer control of loops with dead time", Chem. Eng. Prog. 53, 1957) with no sensor
  noise in it, but it is the rate T ahead less T times today's acceleration.

What each option bought under ``realistic`` conditions, and why the position sensor is
already synchronised with the command delay: docs/controllers.md, "Synchronisation with
the delay and the actuator".
"""

from __future__ import annotations

import dataclasses
import math

from hyperftc.controllers.base import Controller, Guidance, check_fields
from hyperftc.controllers.blocks import LOWPASS2_NCOEF, lowpass2_coeffs, lowpass2_step
from hyperftc.controllers.guidance import altitude_guidance, model_state
from hyperftc.controllers.l1.blocks import lowpass1_coeff, lowpass1_step
from hyperftc.controllers.layout import GL, GL_UNITS, GS, G, declare, entries
from hyperftc.controllers.registry import register, register_configuration
from hyperftc.errors import ConfigError
from hyperftc.numerics import kernel
from hyperftc.scenarios.references import R
from hyperftc.vehicle.parameters import X
from hyperftc.vehicle.terms import control_terms

# parameter entries after the guidance header; then the options: position sync (0 end,
# 1 mean), position source (0 measured, 1 model), delay and horizon (samples), and the
# elevator model's coefficients (lowpass2_coeffs; identity for an ideal elevator)
PARAMS = declare("INDIParams", ("KV", "KQ", "AV", "AQ", "ORDER", "SYNC", "MODEL", "ND", "NH", "PRED",
                                ("ACT", LOWPASS2_NCOEF)), after=G)
P_KV, P_KQ, P_AV, P_AQ, P_ORDER, P_SYNC, P_MODEL, P_ND, P_NH, P_PRED, P_ACT = entries(PARAMS)
N_PARAMS = PARAMS.END
#: longest elevator delay the model holds, samples
MAX_DELAY = 16
# state entries after the guidance header: previous measured V and Q, then the filter
# states (two stages each) of the acceleration estimates and of the actuator positions;
# then the previous positions (position_sync mean), the elevator model ([y, y_dot], its
# position, the last command, a scratch pair for the prediction, the delay line's head
# and ring buffer)
STATE = declare("INDIState", ("VPREV", "QPREV", ("VDOT", 2), ("PHI", 2), ("QDOT", 2), ("DE", 2),
                              "PHILAST", "DELAST", ("ACT", 2), "UCLAST", ("SCR", 2), "HEAD",
                              ("BUF", MAX_DELAY)), after=GS)
(S_VPREV, S_QPREV, S_VDOT, S_PHI, S_QDOT, S_DE, S_PHILAST, S_DELAST, S_ACT, S_UCLAST, S_SCR, S_HEAD,
 S_BUF) = entries(STATE)
N_STATE = STATE.END
POSITION_SYNC = ("end", "mean")
POSITION = ("measured", "model")
PREDICTION = ("sensed", "commanded")


@register
@dataclasses.dataclass(frozen=True)
class INDI(Controller):
    """INDI on V and Q (gains in 1/s, filter bandwidths in rad/s); see the module docstring."""

    K_V: float = 1.0  # velocity error pole of nu_V (1/s), as the L1 velocity loop
    K_Q: float = 10.0  # pitch-rate error pole of nu_Q (1/s), as the L1 pitch loop
    bandwidth_V: float = 3.0  # rad/s, filter H on the velocity channel
    bandwidth_Q: float = 30.0  # rad/s, filter H on the pitch channel
    filter_order: int = 2  # 0: no filter, 1: w/(s+w), 2: (w/(s+w))^2
    guidance: Guidance = Guidance()
    # options (module docstring); the elevator as the designer knows it
    position_sync: str = "end"  # "end": u_k; "mean": (u_k + u_(k-1))/2, the difference's delay
    position: str = "measured"  # "measured" (the sensor) or "model" (the elevator model)
    actuator_wn: float = 0.0  # rad/s, second-order elevator model (0: follows its command)
    actuator_zeta: float = 0.7
    actuator_delay: float = 0.0  # s, the elevator command's transport delay (whole samples)
    prediction_horizon: float = 0.0  # s, nu_Q on the pitch rate predicted this far (0: off)
    prediction: str = "sensed"  # "sensed": Q_dot_0 and the model; "commanded": the model alone

    name = "indi"
    n_params = N_PARAMS
    n_state = N_STATE
    log_layout = GL
    log_units = GL_UNITS
    tunables = {"guidance.K_theta": (1.0, 5.0),
                "K_V": (0.2, 5.0), "K_Q": (2.0, 40.0), "bandwidth_V": (1.0, 30.0),
                "bandwidth_Q": (3.0, 60.0)}

    def __post_init__(self):
        if isinstance(self.guidance, dict):
            object.__setattr__(self, "guidance", Guidance(**self.guidance))
        check_fields(self, "INDI")  # types first: a bool is not a number (K_V = true)
        for name in ("K_V", "K_Q", "bandwidth_V", "bandwidth_Q"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"INDI parameter {name} must be positive, got {v!r}")
        if self.filter_order not in (0, 1, 2):
            raise ConfigError(f"INDI filter_order must be 0, 1 or 2, got {self.filter_order!r}")
        if self.position_sync not in POSITION_SYNC:
            raise ConfigError(f"INDI position_sync must be one of {', '.join(POSITION_SYNC)}, "
                              f"got {self.position_sync!r}")
        if self.position not in POSITION:
            raise ConfigError(f"INDI position must be one of {', '.join(POSITION)}, "
                              f"got {self.position!r}")
        if self.prediction not in PREDICTION:
            raise ConfigError(f"INDI prediction must be one of {', '.join(PREDICTION)}, "
                              f"got {self.prediction!r}")
        for name in ("actuator_wn", "actuator_delay", "prediction_horizon"):
            if getattr(self, name) < 0:
                raise ConfigError(f"INDI parameter {name} must be >= 0, got {getattr(self, name)!r}")
        if not self.actuator_zeta > 0:
            raise ConfigError(f"INDI actuator_zeta must be positive, got {self.actuator_zeta!r}")

    def _pack(self, cp, cs, nominal, x0, u0, dt, faults):
        cp[P_KV] = self.K_V
        cp[P_KQ] = self.K_Q
        cp[P_AV] = lowpass1_coeff(self.bandwidth_V, dt)
        cp[P_AQ] = lowpass1_coeff(self.bandwidth_Q, dt)
        cp[P_ORDER] = self.filter_order
        cp[P_SYNC] = POSITION_SYNC.index(self.position_sync)
        cp[P_MODEL] = POSITION.index(self.position)
        cp[P_ND] = samples(self.actuator_delay, dt, "actuator_delay", MAX_DELAY)
        cp[P_NH] = samples(self.prediction_horizon, dt, "prediction_horizon", None, exact=False)
        cp[P_PRED] = PREDICTION.index(self.prediction)
        if self.actuator_wn > 0:
            cp[P_ACT:P_ACT + LOWPASS2_NCOEF] = lowpass2_coeffs(self.actuator_wn, self.actuator_zeta, dt)
        else:  # an ideal elevator: y = u
            cp[P_ACT:P_ACT + LOWPASS2_NCOEF] = (0.0, 0.0, 0.0, 0.0, 1.0, 0.0)
        init_indi_state(cs, x0, u0)


def samples(seconds: float, dt: float, what: str, most: int | None, exact: bool = True) -> int:
    """``seconds`` as a whole number of samples (a delay must be one; a horizon is rounded)."""
    n = round(seconds / dt)
    if exact and abs(n * dt - seconds) > 1e-9 * max(dt, 1.0):
        raise ConfigError(f"INDI {what} must be a whole number of samples of {dt:g} s, got {seconds:g}")
    if most is not None and n > most:
        raise ConfigError(f"INDI {what} is at most {most} samples ({most * dt:g} s), got {seconds:g}")
    return n


def init_indi_state(cs, x0, u0):
    """Filters at rest at the initial (trim) point: zero accelerations, positions held; the
    elevator model at rest at the trim position, its delay line full of the trim command."""
    cs[S_VPREV] = x0[X.V]
    cs[S_QPREV] = x0[X.Q]
    cs[S_VDOT:S_VDOT + 2] = 0.0
    cs[S_QDOT:S_QDOT + 2] = 0.0
    cs[S_PHI:S_PHI + 2] = u0[0]
    cs[S_DE:S_DE + 2] = u0[1]
    cs[S_PHILAST] = u0[0]
    cs[S_DELAST] = u0[1]
    cs[S_ACT] = u0[1]
    cs[S_ACT + 1] = 0.0
    cs[S_UCLAST] = u0[1]
    cs[S_HEAD] = 0.0
    cs[S_BUF:S_BUF + MAX_DELAY] = u0[1]


@kernel(inline=True)
def indi_filter(cs, i, v, a, order):
    """H[v] = (w/(s + w))^order of the module docstring, stages in ``cs[i]``, ``cs[i + 1]``."""
    if order == 0.0:
        return v
    y = lowpass1_step(cs[i], v, a)
    cs[i] = y
    if order == 2.0:
        y = lowpass1_step(cs[i + 1], y, a)
        cs[i + 1] = y
    return y


@kernel(inline=True)
def indi_increment(u0_f, xdot_f, nu, b):
    """The increment law u = u_0 + b^-1 (nu - x_dot_0) (Sieberling, Chu & Mulder 2010)."""
    return u0_f + (nu - xdot_f) / b


@kernel(inline=True)
def indi_estimates(cp, cs, i_prev, i_xdot, i_u, x_now, u_meas, a):
    """The filtered backward difference of the measured ``x_now`` and the filtered actuator
    position ``u_meas`` (the same H): ``(x_dot_0, u_0)`` of the increment law."""
    order = cp[P_ORDER]
    d = (x_now - cs[i_prev]) / cp[G.dt]
    cs[i_prev] = x_now
    xdot_f = indi_filter(cs, i_xdot, d, a, order)
    u0_f = indi_filter(cs, i_u, u_meas, a, order)
    return xdot_f, u0_f


@kernel(inline=True)
def indi_channel(cp, cs, i_prev, i_xdot, i_u, x_now, u_meas, nu, b, a):
    """One INDI channel: :func:`indi_estimates`, then :func:`indi_increment`."""
    xdot_f, u0_f = indi_estimates(cp, cs, i_prev, i_xdot, i_u, x_now, u_meas, a)
    return indi_increment(u0_f, xdot_f, nu, b)


@kernel(inline=True)
def synced_position(cp, cs, i_last, u):
    """The position that belongs with the backward difference: ``u`` (``position_sync``
    end) or the mean (u + u_prev)/2 over the same sample, its half-sample delay (mean)."""
    if cp[P_SYNC] == 0.0:
        return u
    m = 0.5 * (u + cs[i_last])
    cs[i_last] = u
    return m


@kernel(inline=True)
def model_advance(cp, cs, u_cmd):
    """One sample of the elevator model after the command ``u_cmd``: the delay line
    (``actuator_delay`` samples, as the simulator's) then the second-order actuator."""
    nd = int(cp[P_ND])
    c = u_cmd
    if nd > 0:
        i = int(cs[S_HEAD])
        c = cs[S_BUF + i]
        cs[S_BUF + i] = u_cmd
        i += 1
        cs[S_HEAD] = 0.0 if i == nd else float(i)
    lowpass2_step(cs[S_ACT:S_ACT + 2], c, cp[P_ACT:P_ACT + LOWPASS2_NCOEF])
    cs[S_UCLAST] = u_cmd


@kernel(inline=True)
def predicted_rate(cp, cs, q_now, qdot_0, u_0, b):
    """Q predicted ``prediction_horizon`` ahead: q_now + sum_j dt (qdot_0 + b (u_j - u_0)),
    u_j the elevator model's positions over the horizon's samples (the commands in the
    delay line, oldest first, then the last command held), from its present state; with
    ``position_sync`` mean, u_j is the mean over the sample, as u_0 is."""
    nh = int(cp[P_NH])
    nd = int(cp[P_ND])
    head = int(cs[S_HEAD])
    scr = cs[S_SCR:S_SCR + 2]
    scr[0] = cs[S_ACT]
    scr[1] = cs[S_ACT + 1]
    coef = cp[P_ACT:P_ACT + LOWPASS2_NCOEF]
    mean = cp[P_SYNC] == 1.0
    prev = scr[0]
    s = 0.0
    for j in range(nh):
        c = cs[S_UCLAST]
        if j < nd:
            c = cs[S_BUF + (head + j) % nd]
        y = lowpass2_step(scr, c, coef)
        s += (0.5 * (y + prev) if mean else y) - u_0
        prev = y
    return q_now + cp[G.dt] * (nh * qdot_0 + b * s)


@kernel(inline=True)
def indi_step(cp, cs, pn, t, x, ref, u_meas, u_out, log):
    """One sample of INDI: writes [phi, delta_e] commands to ``u_out``."""
    xm = model_state(cp, cs, x)
    V0, Vc, Q0, Qc, G0, Ga, de_eq, h_dot = control_terms(xm, u_meas[0], cp[G.de_min],
                                                        cp[G.de_max], pn)
    # velocity: V_dot = V_0 + V_c phi, V_0 from the sensors
    nu_V = ref[R.V_dot] - cp[P_KV] * (x[X.V] - ref[R.V])
    phi_0 = synced_position(cp, cs, S_PHILAST, u_meas[0])
    phi = indi_channel(cp, cs, S_VPREV, S_VDOT, S_PHI, x[X.V], phi_0, nu_V, Vc, cp[P_AV])
    u_out[0] = min(max(phi, cp[G.phi_min]), cp[G.phi_max])
    # pitch: the guidance chain's (Q_c, Q_c_dot), Q_dot = Q_0 + Q_c delta_e, Q_0 from the sensors
    Q_c, Q_c_dot = altitude_guidance(cp, cs, xm, ref, G0, Ga, h_dot, log)
    de_pos = u_meas[1] if cp[P_MODEL] == 0.0 else cs[S_ACT]
    de_0 = synced_position(cp, cs, S_DELAST, de_pos)
    qdot_f, de0_f = indi_estimates(cp, cs, S_QPREV, S_QDOT, S_DE, x[X.Q], de_0, cp[P_AQ])
    Q_fb = x[X.Q]
    if cp[P_NH] > 0.0:
        if cp[P_PRED] == 0.0:
            Q_fb = predicted_rate(cp, cs, x[X.Q], qdot_f, de0_f, Qc)
        else:  # the commanded increments alone: no sensed acceleration, about the model's position
            Q_fb = predicted_rate(cp, cs, x[X.Q], 0.0, cs[S_ACT], Qc)
    nu_Q = Q_c_dot - cp[P_KQ] * (Q_fb - Q_c)
    de = indi_increment(de0_f, qdot_f, nu_Q, Qc)
    u_out[1] = min(max(de, cp[G.de_min]), cp[G.de_max])
    model_advance(cp, cs, u_out[1])
    log[GL.a_V] = nu_V
    log[GL.a_Q] = nu_Q


INDI.step = staticmethod(indi_step)  # the kernel the compiled loop samples


@register
@dataclasses.dataclass(frozen=True)
class SynchronisedINDI(INDI):
    """INDI with the options on (module docstring): position and acceleration through the
    same filter and the same delay, and nu_Q on the pitch rate predicted over the elevator's
    known delay with its model, from the commanded increments (the sensed acceleration in
    the prediction doubles the gyro noise in nu_Q, docs/controllers.md).  The elevator it
    knows is the ``realistic`` preset's (docs/conditions.md: 50 rad/s, damping 0.7, 20 ms
    command delay); the prediction horizon is tuned with the gains."""

    position_sync: str = "mean"
    actuator_wn: float = 50.0
    actuator_zeta: float = 0.7
    actuator_delay: float = 0.02
    prediction_horizon: float = 0.02
    prediction: str = "commanded"

    name = "indi-sync"
    tunables = {**INDI.tunables, "prediction_horizon": (0.0, 0.08)}

#: indi tuned under realistic conditions with the tuner's shared budget (docs/tuning.md, docs/compare.md)
register_configuration("indi-tuned", "indi", "indi-tuned.toml")
#: indi-sync tuned the same way; not better on the held-out set than indi-tuned (docs/tuning.md)
register_configuration("indi-sync-tuned", "indi-sync", "indi-sync-tuned.toml")
