"""Sensors: what the controller measures of the state, and the sensor faults.

Kernel :func:`sense` runs once per controller sample.  Per state it applies, in order,
the optional first-order sensor lag, the white noise (pre-drawn, one row per sample),
the constant bias, then the sensor faults (``bias``, ``drift``, ``stuck``, ``noise`` on a
measured state, see :mod:`hyperftc.faults.models`); an unmeasured state is reported at
its hold value (its trim value: the controller sees no deviation).  The plant's state is
never changed.  The table comes from :class:`hyperftc.conditions.Conditions`.
"""

from __future__ import annotations

import math

import numpy as np

from hyperftc.faults.models import F_CHANNEL, F_END, F_KIND, F_ONSET, F_VALUE, SENSOR_CHANNEL0, FaultKind
from hyperftc.numerics import kernel
from hyperftc.vehicle.parameters import N_STATES

#: Sensor table layout, per state i: row i of an (N_STATES, SN_COLS) array.  SN_LAG is the
#: lag's step gain 1 - exp(-dt/tau) (0 = no lag); SN_MEASURED 1 or 0; SN_HOLD the value an
#: unmeasured state is reported at.
SN_BIAS, SN_LAG, SN_MEASURED, SN_HOLD = range(4)
SN_COLS = 4


def sensor_table(bias=None, lag_time_constant: float = 0.0, dt: float = 0.01, measured=None,
                 hold=None, n_states: int | None = None) -> np.ndarray:
    """Pack per-state biases, the sensor lag (s; 0 = none) at sample time ``dt``, which
    states are measured (booleans; default all) and the hold values of unmeasured ones,
    for ``n_states`` states (default: as many as ``bias`` has, else the flexible vehicle's)."""
    n = n_states if n_states is not None else (len(bias) if bias is not None else N_STATES)
    s = np.zeros((n, SN_COLS))
    s[:, SN_MEASURED] = 1.0
    if bias is not None:
        s[:, SN_BIAS] = bias
    if lag_time_constant > 0.0:
        s[:, SN_LAG] = -math.expm1(-dt / lag_time_constant)
    if measured is not None:
        s[:, SN_MEASURED] = np.asarray(measured, dtype=float)
    if hold is not None:
        s[:, SN_HOLD] = hold
    return s


def sensor_noise_draws(faults: np.ndarray, rows: int, rng) -> np.ndarray:
    """Standard normal draws for the ``noise`` sensor faults: (rows, n_faults), or
    (0, n_faults) when there is none (the column of fault j is read only for fault j)."""
    noisy = [j for j in range(faults.shape[0]) if int(faults[j, F_KIND]) == FaultKind.noise]
    out = np.zeros((rows if noisy else 0, faults.shape[0]))
    for j in noisy:
        out[:, j] = rng.standard_normal(rows)
    return out


def sensor_mode(sens: np.ndarray, faults: np.ndarray) -> int:
    """0 when the sensors only add white noise (no lag, bias, unmeasured state or sensor
    fault: :func:`sense` then takes its short path), else 1."""
    plain = (not np.any(sens[:, SN_LAG] > 0.0) and not np.any(sens[:, SN_BIAS] != 0.0)
             and np.all(sens[:, SN_MEASURED] == 1.0)
             and not np.any(faults[:, F_CHANNEL] >= SENSOR_CHANNEL0))
    return 0 if plain else 1


@kernel(inline=True)
def sense(k, t, x, noise, sens, sstate, faults, fstate, srand, xm, mode):
    """The measured state ``xm`` at sample ``k`` (time ``t``) of the true state ``x``
    (``mode``: :func:`sensor_mode`)."""
    has_noise = noise.shape[0] > 0
    if mode == 0:
        for i in range(x.shape[0]):
            xm[i] = x[i] + noise[k, i] if has_noise else x[i]
        return
    for i in range(x.shape[0]):
        lag = sens[i, SN_LAG]
        v = x[i]
        if lag > 0.0:
            v = sstate[i] + lag * (x[i] - sstate[i])
            sstate[i] = v
        if has_noise:
            v = v + noise[k, i]
        b = sens[i, SN_BIAS]
        if b != 0.0:
            v = v + b
        xm[i] = v
    for j in range(faults.shape[0]):
        i = int(faults[j, F_CHANNEL]) - SENSOR_CHANNEL0
        if i < 0:
            continue  # an actuator fault
        kind = int(faults[j, F_KIND])
        onset = faults[j, F_ONSET]
        if not (onset <= t < faults[j, F_END]):
            if kind == FaultKind.stuck:
                fstate[j] = np.nan
            continue
        v = faults[j, F_VALUE]
        if kind == FaultKind.bias:
            xm[i] = xm[i] + v
        elif kind == FaultKind.drift:
            xm[i] = xm[i] + v * (t - onset)
        elif kind == FaultKind.noise:
            xm[i] = xm[i] + v * srand[k, j]
        elif kind == FaultKind.stuck:
            if math.isnan(fstate[j]):
                fstate[j] = xm[i] if math.isnan(v) else v
            xm[i] = fstate[j]
    for i in range(x.shape[0]):
        if sens[i, SN_MEASURED] == 0.0:
            xm[i] = sens[i, SN_HOLD]
