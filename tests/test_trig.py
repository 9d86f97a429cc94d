"""Check cases for the sin/cos polynomials of the equations of motion (``hyperftc.trig``).

======================  =================================================================
Case                    What it verifies
======================  =================================================================
one ulp on the domain   the compiled ``sincos`` is within one unit in the last place of
                        ``math.sin``/``math.cos`` at 200,000 points of [-pi/4, pi/4],
                        the end points and tiny arguments included
graceful outside        beyond the domain the error grows smoothly: below 2e-14 up to
                        0.95 rad, below 1e-9 up to 1.5 rad, and large by 3 rad (so the
                        domain limit is real)
identities              sin^2 + cos^2 = 1 and odd/even symmetry to round-off
compiled vs Python      ``pure_python(sincos)`` agrees with the kernel to one ulp
complex step            Im sin(x + ih)/h = cos x and Im cos(x + ih)/h = -sin x, which the
                        complex-step linearisation relies on
dynamics use it         ``derivatives`` at a state uses these values: V_dot matches a
                        hand evaluation with math.sin/cos to 1e-13 relative
domain enforced         ``Vehicle.derivatives`` rejects |alpha| or |gamma| > 45 deg
======================  =================================================================
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hyperftc.errors import StateError
from hyperftc.numerics import kernel, pure_python
from hyperftc.trig import ANGLE_LIMIT, sincos
from hyperftc.vehicle import Vehicle, X


@kernel
def _table(xs, out):
    for i in range(xs.shape[0]):
        s, c = sincos(xs[i])
        out[i, 0] = s
        out[i, 1] = c


def table(xs):
    xs = np.ascontiguousarray(xs, dtype=float)
    out = np.empty((xs.size, 2))
    _table(xs, out)
    return out


def ulps(got, want):
    return np.abs(got - want) / np.spacing(np.abs(want))


def test_within_one_ulp_on_the_domain():
    rng = np.random.default_rng(7)
    xs = np.concatenate([rng.uniform(-ANGLE_LIMIT, ANGLE_LIMIT, 200_000),
                         [0.0, 1e-300, -1e-20, 1e-8, ANGLE_LIMIT, -ANGLE_LIMIT],
                         np.geomspace(1e-12, ANGLE_LIMIT, 2000)])
    got = table(xs)
    assert ulps(got[:, 0], np.sin(xs)).max() <= 1.0
    assert ulps(got[:, 1], np.cos(xs)).max() <= 1.0
    assert tuple(table([0.0])[0]) == (0.0, 1.0)


def test_error_grows_smoothly_outside_the_domain():
    def worst(lo, hi):
        xs = np.linspace(lo, hi, 20001)
        got = table(xs)
        return max(np.abs(got[:, 0] - np.sin(xs)).max(), np.abs(got[:, 1] - np.cos(xs)).max())

    assert worst(ANGLE_LIMIT, 0.95) < 2e-14
    assert worst(0.95, 1.5) < 1e-9
    assert worst(2.5, 3.0) > 1e-6  # the polynomials are not a general sin/cos


def test_identities():
    xs = np.linspace(-ANGLE_LIMIT, ANGLE_LIMIT, 10001)
    got = table(xs)
    assert np.abs(got[:, 0] ** 2 + got[:, 1] ** 2 - 1.0).max() < 4e-16
    neg = table(-xs)
    assert np.array_equal(neg[:, 0], -got[:, 0]) and np.array_equal(neg[:, 1], got[:, 1])


def test_compiled_and_python_agree():
    py = pure_python(sincos)
    assert py is not sincos
    for x in np.linspace(-ANGLE_LIMIT, ANGLE_LIMIT, 999):
        s, c = sincos(x)
        ps, pc = py(float(x))
        assert abs(s - ps) <= np.spacing(abs(ps)) and abs(c - pc) <= np.spacing(pc)


def test_complex_step_gives_the_derivatives():
    h = 1e-20
    for x in (-0.7, -0.1, 0.0, 0.3, 0.75):
        s, c = sincos(complex(x, h))
        assert s.imag / h == pytest.approx(math.cos(x), rel=1e-15, abs=1e-16)
        assert c.imag / h == pytest.approx(-math.sin(x), rel=1e-15, abs=1e-16)


def test_dynamics_use_the_polynomials_to_round_off():
    veh = Vehicle()
    trim = veh.trim(8000.0, 80000.0)
    x = trim.state.copy()
    x[X.gamma] = 0.3
    x[X.theta] = 0.3 + math.radians(5.0)
    T, D, L, M, *_ = veh.forces(x, trim.control)
    p = veh.params
    alpha = x[X.theta] - x[X.gamma]
    V_dot = (T * math.cos(alpha) - D) / p.m - p.g * math.sin(x[X.gamma])
    gamma_dot = (L + T * math.sin(alpha)) / (p.m * x[X.V]) - p.g * math.cos(x[X.gamma]) / x[X.V]
    d = veh.derivatives(x, trim.control)
    assert d[X.V] == pytest.approx(V_dot, rel=1e-13)
    assert d[X.gamma] == pytest.approx(gamma_dot, rel=1e-13)
    assert d[X.h] == pytest.approx(x[X.V] * math.sin(x[X.gamma]), rel=1e-15)


@pytest.mark.parametrize("gamma, alpha_deg, what", [(0.0, 50.0, "angle of attack"),
                                                    (0.9, 0.0, "flight-path angle"),
                                                    (-0.8, -3.0, "flight-path angle")])
def test_vehicle_rejects_states_outside_the_angle_domain(gamma, alpha_deg, what):
    veh = Vehicle()
    x = veh.trim(8000.0, 80000.0).state.copy()
    x[X.gamma] = gamma
    x[X.theta] = gamma + math.radians(alpha_deg)
    with pytest.raises(StateError, match=what):
        veh.derivatives(x, [0.2, 0.0])
