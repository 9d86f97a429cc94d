"""Run metrics accumulated sample by sample inside the compiled loop (no history needed).

:func:`accumulate` is called by the loop once per sample with what that sample wrote;
:func:`finalize` turns the accumulator into the metrics of
:func:`hyperftc.simulation.metrics.compute_metrics` (the same keys, equal to round-off:
sums are taken in sample order instead of numpy's pairwise order).  A campaign can so
judge a run without materialising or re-reading its 50,000-row history; only the
elevator's high-frequency content needs the elevator history (an FFT), which the caller
computes where it keeps that one column.
"""

from __future__ import annotations

import enum
import math

import numpy as np

from hyperftc.numerics import kernel
from hyperftc.scenarios.references import R
from hyperftc.vehicle.parameters import N_STATES, X


class M(enum.IntEnum):
    """Accumulator layout (one float array of ``M.END`` entries per run)."""

    t_settle = 0  # errors are judged from this time on (input)
    tol = 1  # saturation tolerance, rad (input)
    phi_lo = 2  # limits (input)
    phi_hi = 3
    de_lo = 4
    de_hi = 5
    rows = 6  # rows seen
    t_last = 7
    # errors from t_settle on (_s), and over all rows (_a, used when no row is past t_settle)
    n_V_s = 8
    sq_V_s = 9
    max_V_s = 10
    n_h_s = 11
    sq_h_s = 12
    max_h_s = 13
    n_V_a = 14
    sq_V_a = 15
    max_V_a = 16
    n_h_a = 17
    sq_h_a = 18
    max_h_a = 19
    last_V = 20
    last_h = 21
    max_gamma = 22
    max_alpha = 23
    max_eta1 = 24
    max_eta2 = 25
    max_eta3 = 26
    # controls (finite samples of the actuator positions)
    n_u = 27
    de0 = 28
    phi0 = 29
    sq_de = 30  # sum (de - de0)^2
    sq_phi = 31
    de_prev = 32
    sq_rate = 33  # sum (de_k - de_(k-1))^2
    sat_de = 34
    sat_phi = 35
    # commanded elevator rate (the rate rule's inputs): the conditions' limit (input), then
    # count, square sum of the differences, differences above the limit, previous command,
    # from t_settle on (_s) and over all rows (_a)
    rate_lim_dps = 36
    rate_step = 37  # the limit as a command difference per sample, rad (input)
    n_c_s = 38
    sq_c_s = 39
    exc_c_s = 40
    prev_c_s = 41
    n_c_a = 42
    sq_c_a = 43
    exc_c_a = 44
    prev_c_a = 45
    END = 46


def new_accumulator(t_settle: float, limits, tol: float = 1e-9, rate_limit_dps: float = 0.0,
                    dt: float = 0.0) -> np.ndarray:
    """A fresh accumulator for a run judged from ``t_settle`` with ``limits`` (phi_lo, phi_hi,
    de_lo, de_hi) under an elevator rate limit ``rate_limit_dps`` (0 = none) at sample ``dt``."""
    acc = np.zeros(M.END)
    acc[M.t_settle] = t_settle
    acc[M.tol] = tol
    acc[M.rate_lim_dps] = rate_limit_dps
    acc[M.rate_step] = math.radians(rate_limit_dps) * dt
    acc[M.phi_lo], acc[M.phi_hi], acc[M.de_lo], acc[M.de_hi] = limits
    for k in (M.max_V_s, M.max_h_s, M.max_V_a, M.max_h_a, M.max_gamma, M.max_alpha, M.max_eta1,
              M.max_eta2, M.max_eta3):
        acc[k] = -1.0  # "no finite sample yet"
    return acc


@kernel(inline=True)
def _max_abs(acc, k, v):
    if math.isfinite(v):
        a = abs(v)
        if a > acc[k]:
            acc[k] = a


@kernel(inline=True)
def _error(acc, n, e):
    """Count, square sum and largest |e| at acc[n], acc[n + 1], acc[n + 2] (finite e only)."""
    if math.isfinite(e):
        acc[n] += 1.0
        acc[n + 1] += e * e
        if abs(e) > acc[n + 2]:
            acc[n + 2] = abs(e)


@kernel(inline=True)
def _rate(acc, n, v):
    """Commanded-rate sums at acc[n .. n + 3] (count, square sum, above the limit, previous)."""
    if math.isfinite(v):
        if acc[n] > 0.0:
            r = v - acc[n + 3]
            acc[n + 1] += r * r
            if abs(r) > acc[M.rate_step]:
                acc[n + 2] += 1.0
        acc[n] += 1.0
        acc[n + 3] = v


@kernel(inline=True)
def accumulate(acc, t, x, ref, phi, de, de_cmd=math.nan):
    """Add one sample: state ``x``, reference ``ref``, actuator positions ``phi``, ``de`` and
    the elevator command ``de_cmd`` (NaN on the row where a run stopped: only its state
    counts)."""
    if t >= acc[M.t_settle]:
        _rate(acc, M.n_c_s, de_cmd)
    _rate(acc, M.n_c_a, de_cmd)
    acc[M.rows] += 1.0
    acc[M.t_last] = t
    eV = x[X.V] - ref[R.V]
    eh = x[X.h] - ref[R.h]
    acc[M.last_V] = eV
    acc[M.last_h] = eh
    if t >= acc[M.t_settle]:
        _error(acc, M.n_V_s, eV)
        _error(acc, M.n_h_s, eh)
    _error(acc, M.n_V_a, eV)
    _error(acc, M.n_h_a, eh)
    _max_abs(acc, M.max_gamma, x[X.gamma])
    _max_abs(acc, M.max_alpha, x[X.theta] - x[X.gamma])
    if x.shape[0] == N_STATES:  # the flexible layout's elastic states (else they stay NaN)
        _max_abs(acc, M.max_eta1, x[X.eta1])
        _max_abs(acc, M.max_eta2, x[X.eta2])
        _max_abs(acc, M.max_eta3, x[X.eta3])
    if math.isfinite(de):
        tol = acc[M.tol]
        if acc[M.n_u] == 0.0:
            acc[M.de0] = de
            acc[M.phi0] = phi
        else:
            r = de - acc[M.de_prev]
            acc[M.sq_rate] += r * r
        acc[M.n_u] += 1.0
        d = de - acc[M.de0]
        acc[M.sq_de] += d * d
        p = phi - acc[M.phi0]
        acc[M.sq_phi] += p * p
        acc[M.de_prev] = de
        if de <= acc[M.de_lo] + tol or de >= acc[M.de_hi] - tol:
            acc[M.sat_de] += 1.0
        if phi <= acc[M.phi_lo] + tol or phi >= acc[M.phi_hi] - tol:
            acc[M.sat_phi] += 1.0


def finalize(acc: np.ndarray, status: str, dt: float, hf=(0.0, 0.0)) -> dict:
    """The metrics of :func:`~hyperftc.simulation.metrics.compute_metrics` from an accumulator
    (``hf``: the elevator's (fraction, rms) above the cut-off, computed by the caller)."""
    nan = math.nan
    # the window of the errors: from t_settle on, or every row when none is past it
    w = M.n_V_s if acc[M.rows] > 0 and acc[M.t_last] >= acc[M.t_settle] else M.n_V_a
    nV, sqV, mxV, nh, sqh, mxh = (float(v) for v in acc[w:w + 6])

    def mx(v):
        return float(v) if v >= 0.0 else nan

    def rms(sq, count):
        return float(math.sqrt(sq / count)) if count > 0 else nan

    nu = acc[M.n_u]
    c = M.n_c_s if w == M.n_V_s else M.n_c_a
    nc = acc[c] - 1.0  # differences of the commands in the window
    lim = float(acc[M.rate_lim_dps])
    return {
        "status": status,
        "t_end": float(acc[M.t_last]) if acc[M.rows] else 0.0,
        "completed": status == "ok",
        "max_abs_velocity_error": mx(mxV),
        "rms_velocity_error": rms(sqV, nV),
        "max_abs_altitude_error": mx(mxh),
        "rms_altitude_error": rms(sqh, nh),
        "final_abs_velocity_error": float(abs(acc[M.last_V])) if acc[M.rows] else nan,
        "final_abs_altitude_error": float(abs(acc[M.last_h])) if acc[M.rows] else nan,
        "max_abs_flight_path_angle": mx(acc[M.max_gamma]),
        "max_abs_alpha_deg": math.degrees(mx(acc[M.max_alpha])),
        "elevator_effort_rms_deg": math.degrees(rms(acc[M.sq_de], nu)),
        "elevator_rate_rms_dps": math.degrees(rms(acc[M.sq_rate], nu - 1) / dt) if nu > 1 and dt else nan,
        "elevator_hf_fraction": float(hf[0]),
        "elevator_hf_rms_deg": math.degrees(hf[1]),
        "phi_effort_rms": rms(acc[M.sq_phi], nu),
        "elevator_saturation_fraction": float(acc[M.sat_de] / nu) if nu else nan,
        "phi_saturation_fraction": float(acc[M.sat_phi] / nu) if nu else nan,
        "max_abs_eta1": mx(acc[M.max_eta1]),
        "max_abs_eta2": mx(acc[M.max_eta2]),
        "max_abs_eta3": mx(acc[M.max_eta3]),
        "elevator_cmd_rate_rms_dps": math.degrees(rms(acc[c + 1], nc)) / dt if nc > 0 and dt else nan,
        "elevator_rate_limit_dps": lim,
        "elevator_rate_excess_fraction": float(acc[c + 2] / nc) if lim > 0.0 and nc > 0 else 0.0,
    }
