"""Altitude guidance shared by the PID and L1 controllers: the backstepping chain
h -> gamma -> theta -> Q of the paper's eqs. (25)-(33), with command filters.

The paper differentiates the virtual controls analytically through its
simplified model (eq. 35, with unknown omega_gamma derivatives).  We use command
filters on theta_c and Q_c instead (the second-order low-pass of
:mod:`hyperftc.controllers.blocks`, exact discretisation): their derivative is a
filter state, so no measured signal is ever differentiated.
"""

from __future__ import annotations

import math

import numpy as np

from hyperftc.controllers.blocks import LOWPASS2_NCOEF, lowpass2_coeffs, lowpass2_step
from hyperftc.controllers.layout import GL, GS, G
from hyperftc.numerics import kernel
from hyperftc.scenarios.references import R
from hyperftc.vehicle.parameters import N_STATES, X

# the command filters read these entries as contiguous slices (lowpass2_step)
assert G.th_g2 == G.th_f11 + LOWPASS2_NCOEF - 1 and G.q_g2 == G.q_f11 + LOWPASS2_NCOEF - 1
assert GS.th_yd == GS.th_y + 1 and GS.q_yd == GS.q_y + 1


def pack_guidance(cp: np.ndarray, *, dt, K_h, K_gamma, K_theta, gamma_max, alpha_max,
                  phi_limits, de_limits, w_theta, w_q, zeta_f, w_eta, elastic=True) -> None:
    cp[G.dt] = dt
    cp[G.K_h] = K_h
    cp[G.K_gamma] = K_gamma
    cp[G.K_theta] = K_theta
    cp[G.gamma_max] = math.sin(gamma_max)
    cp[G.alpha_max] = alpha_max
    cp[G.phi_min], cp[G.phi_max] = phi_limits
    cp[G.de_min], cp[G.de_max] = de_limits
    cp[G.th_f11:G.th_f11 + LOWPASS2_NCOEF] = lowpass2_coeffs(w_theta, zeta_f, dt)
    cp[G.q_f11:G.q_f11 + LOWPASS2_NCOEF] = lowpass2_coeffs(w_q, zeta_f, dt)
    cp[G.eta_a] = math.exp(-w_eta * dt) if w_eta > 0 else 1.0
    cp[G.elastic] = 1.0 if elastic else 0.0


def init_guidance(cs: np.ndarray, x0: np.ndarray) -> None:
    cs[GS.th_y] = x0[X.theta]
    cs[GS.th_yd] = 0.0
    cs[GS.q_y] = x0[X.Q]
    cs[GS.q_yd] = 0.0
    if len(x0) == N_STATES:  # the flexible layout: the elastic filter starts at trim
        cs[GS.eta1] = x0[X.eta1]
        cs[GS.eta2] = x0[X.eta2]
        cs[GS.eta3] = x0[X.eta3]


@kernel(inline=True, refcount=True)  # returns a view: needs numba's runtime
def model_state(cp, cs, x):
    """The flight state as the control-oriented model uses it (a view into ``cs``, as
    long as ``x``).

    Rigid states as measured; on a vehicle with elastic states (``G.elastic``) the
    deflections low-pass filtered (bandwidth ``w_eta``, far below the 21-109 rad/s modes)
    and their rates zero, so that no control law feeds the structural modes back at their
    own frequencies.
    """
    n = x.shape[0]
    xm = cs[GS.xm:GS.xm + n]
    for i in range(n):
        xm[i] = x[i]
    if cp[G.elastic] == 0.0:
        return xm
    a = cp[G.eta_a]
    cs[GS.eta1] = a * cs[GS.eta1] + (1.0 - a) * x[X.eta1]
    cs[GS.eta2] = a * cs[GS.eta2] + (1.0 - a) * x[X.eta2]
    cs[GS.eta3] = a * cs[GS.eta3] + (1.0 - a) * x[X.eta3]
    xm[X.eta1] = cs[GS.eta1]
    xm[X.eta2] = cs[GS.eta2]
    xm[X.eta3] = cs[GS.eta3]
    xm[X.eta1_dot] = 0.0
    xm[X.eta2_dot] = 0.0
    xm[X.eta3_dot] = 0.0
    return xm


@kernel(inline=True)
def altitude_guidance(cp, cs, x, ref, G0, Ga, h_dot, log):
    """Eqs. (25)-(33): the filtered pitch-rate command (Q_c, Q_c_dot).

    h loop (eq. 26):     gamma_c = asin((h_r_dot - K_h h_e) / V)
    gamma loop (eq. 29): alpha_c from gamma_dot = G_0 + G_a (alpha_c - alpha) with
                         gamma_dot_c - K_gamma (gamma - gamma_c); theta_c = gamma + alpha_c
    theta loop (eq. 32): Q_c = theta_c_dot - K_theta (theta - theta_c)
    (G_0, G_a and h_dot = V sin(gamma) from :func:`~hyperftc.vehicle.dynamics.control_terms`.)
    """
    V = x[X.V]
    gamma = x[X.gamma]
    alpha = x[X.theta] - gamma
    h_e = x[X.h] - ref[R.h]
    h_e_dot = h_dot - ref[R.h_dot]
    s_max = cp[G.gamma_max]  # stored as sin(gamma_max)
    inv_V = 1.0 / V
    s = (ref[R.h_dot] - cp[G.K_h] * h_e) * inv_V
    s_dot = (ref[R.h_ddot] - cp[G.K_h] * h_e_dot - s * ref[R.V_dot]) * inv_V
    if s > s_max:
        s = s_max
        s_dot = 0.0
    elif s < -s_max:
        s = -s_max
        s_dot = 0.0
    gamma_c = math.asin(s)
    gamma_c_dot = s_dot / math.sqrt(1.0 - s * s)  # cos(asin s), |s| <= sin(gamma_max) < 1
    alpha_c = alpha + (gamma_c_dot - cp[G.K_gamma] * (gamma - gamma_c) - G0) / Ga
    a_max = cp[G.alpha_max]
    alpha_c = min(max(alpha_c, -a_max), a_max)
    theta_c = gamma + alpha_c
    # command filter on theta_c -> (theta_f, theta_f_dot)
    theta_f = lowpass2_step(cs[GS.th_y:GS.th_yd + 1], theta_c,
                            cp[G.th_f11:G.th_f11 + LOWPASS2_NCOEF])
    Q_c = cs[GS.th_yd] - cp[G.K_theta] * (x[X.theta] - theta_f)
    # command filter on Q_c -> (Q_f, Q_f_dot)
    lowpass2_step(cs[GS.q_y:GS.q_yd + 1], Q_c, cp[G.q_f11:G.q_f11 + LOWPASS2_NCOEF])
    log[GL.gamma_cmd] = gamma_c
    log[GL.theta_cmd] = theta_c
    log[GL.Q_cmd] = cs[GS.q_y]
    return cs[GS.q_y], cs[GS.q_yd]
