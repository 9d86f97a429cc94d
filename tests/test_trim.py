"""Check cases for trim (``hyperftc.vehicle.trim``, ``Vehicle.trim``).

=======================  ================================================================
Case                     What it verifies
=======================  ================================================================
equilibrium              the trim is a fixed point of ``derivatives``: V_dot, gamma_dot,
                         Q_dot, eta_ddot vanish to 1e-9 of their force scales, theta_dot,
                         eta_dot are zero, h_dot = V sin gamma; the force balance closes
cruise properties        docs/model.md §7 at 8,000 ft/s, 80,000 ft: alpha well under
                         1 deg, elevator near 10 deg, phi in [0.1, 0.2], eta_1 near 1, the
                         modes in their static deflection omega_i^2 eta_i = N_i
manoeuvre end point      at 10,000 ft/s and 100,000 ft (lower qbar) the elevator is larger
climb                    trim at gamma = 0.01 rad is an equilibrium with h_dot = V sin 0.01,
                         and needs more phi than level flight (it lifts the weight)
limits                   tightened elevator limits (5 deg) and phi limits give TrimError;
                         ``check_limits=False`` returns the same equilibrium
bad conditions           StateError for V <= 0, NaN/inf, V or h outside the validity range
C_D^0 variants           the printed -0.01988 and Parker's +0.010131 both trim; the latter
                         needs more phi (more drag) in proportion to the drag difference
compiled kernels         the residual is the plant's derivatives; the Newton polish's
                         Jacobian is the central differences of that residual, to the bit
=======================  ================================================================
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hyperftc.errors import StateError, TrimError
from hyperftc.vehicle import TrimPoint, X

ETA = [X.eta1, X.eta2, X.eta3]
ETA_DOT = [X.eta1_dot, X.eta2_dot, X.eta3_dot]


def scaled_residuals(vehicle, t: TrimPoint) -> np.ndarray:
    """The dynamic rows of eqs. (1), (5) at the trim, in units of the force scales."""
    d = vehicle.derivatives(t.state, t.control)
    p = vehicle.params
    qS = vehicle.dynamic_pressure(t.velocity, t.altitude) * p.S
    return np.array([
        d[X.V] * p.m / qS,                       # force / (qbar S)
        d[X.gamma] * p.m * t.velocity / qS,      # normal force / (qbar S)
        d[X.Q] * p.Iyy / (qS * p.c_bar),         # moment / (qbar S c)
        *(d[ETA_DOT] / qS),                      # modal force / (qbar S)
    ])


def assert_equilibrium(vehicle, t: TrimPoint, gamma: float = 0.0) -> None:
    d = vehicle.derivatives(t.state, t.control)
    assert np.max(np.abs(scaled_residuals(vehicle, t))) < 1e-9
    assert d[X.h] == pytest.approx(t.velocity * math.sin(gamma), rel=1e-12, abs=1e-12)
    assert d[X.theta] == 0.0 and t.state[X.Q] == 0.0
    assert np.all(d[ETA] == 0.0)
    assert t.state[X.V] == t.velocity and t.state[X.h] == t.altitude
    assert t.state[X.gamma] == gamma
    assert t.state[X.theta] - t.state[X.gamma] == pytest.approx(t.alpha, abs=1e-15)


# --- cruise ---------------------------------------------------------------------------------

def test_cruise_trim_is_an_equilibrium(vehicle, cruise_trim):
    assert_equilibrium(vehicle, cruise_trim)
    assert cruise_trim.residual < 1e-9


def test_cruise_force_balance(vehicle, cruise_trim):
    f = vehicle.forces(cruise_trim.state, cruise_trim.control)
    a = cruise_trim.alpha
    W = vehicle.params.m * vehicle.params.g
    assert f.T * math.cos(a) == pytest.approx(f.D, rel=1e-9)        # thrust balances drag
    assert f.L + f.T * math.sin(a) == pytest.approx(W, rel=1e-9)    # lift carries the weight
    assert abs(f.M) < 1e-9 * vehicle.dynamic_pressure(8000, 80000) * 17 * 17
    assert f.D > 0 and f.T > 0 and f.L > 0


def test_cruise_trim_properties(cruise_trim):
    """docs/model.md §7: the paper's vehicle at 8,000 ft/s and 80,000 ft."""
    assert 0.0 < math.degrees(cruise_trim.alpha) < 1.0
    assert 7.0 < math.degrees(cruise_trim.delta_e) < 13.0
    assert 0.1 <= cruise_trim.phi <= 0.2
    assert 0.7 < cruise_trim.eta[0] < 1.3
    assert np.all(np.abs(cruise_trim.eta[1:]) < 0.1 * cruise_trim.eta[0])  # mode 1 dominates


def test_cruise_modes_sit_at_their_static_deflection(vehicle, cruise_trim):
    f = vehicle.forces(cruise_trim.state, cruise_trim.control)
    p = vehicle.params
    for i, N in enumerate((f.N1, f.N2, f.N3)):
        w = getattr(p, f"omega{i + 1}")
        assert w ** 2 * cruise_trim.eta[i] == pytest.approx(N, rel=1e-9, abs=1e-9)


def test_trim_point_accessors(cruise_trim):
    d = cruise_trim.as_dict()
    assert d["alpha_deg"] == pytest.approx(math.degrees(cruise_trim.alpha))
    assert d["elevator_deg"] == pytest.approx(math.degrees(cruise_trim.delta_e))
    assert d["phi"] == cruise_trim.phi == cruise_trim.control[0]
    assert d["eta"] == list(cruise_trim.eta)
    eta = cruise_trim.eta
    eta[0] = 99.0  # a copy, the trim state is untouched
    assert cruise_trim.state[X.eta1] != 99.0


# --- other conditions -------------------------------------------------------------------------

def test_manoeuvre_end_point_needs_more_elevator(vehicle, cruise_trim):
    t = vehicle.trim(10000.0, 100000.0)
    assert_equilibrium(vehicle, t)
    assert vehicle.dynamic_pressure(10000.0, 100000.0) < vehicle.dynamic_pressure(8000.0, 80000.0)
    assert t.delta_e > cruise_trim.delta_e
    assert t.alpha > cruise_trim.alpha  # less qbar: more alpha for the same weight


def test_elevator_grows_as_dynamic_pressure_falls(vehicle):
    # same velocity, climbing through thinner air
    elev = [vehicle.trim(8000.0, h).delta_e for h in (70000.0, 80000.0, 90000.0)]
    assert elev[0] < elev[1] < elev[2]


def test_climbing_trim(vehicle, cruise_trim):
    gamma = 0.01
    t = vehicle.trim(8000.0, 80000.0, flight_path_angle=gamma)
    assert_equilibrium(vehicle, t, gamma)
    d = vehicle.derivatives(t.state, t.control)
    assert d[X.h] == pytest.approx(8000.0 * math.sin(0.01), rel=1e-12)
    assert t.flight_path_angle == gamma
    # climbing at gamma: thrust must also carry m g sin(gamma)
    f = vehicle.forces(t.state, t.control)
    W = vehicle.params.m * vehicle.params.g
    assert f.T * math.cos(t.alpha) - f.D == pytest.approx(W * math.sin(gamma), rel=1e-8)
    assert t.phi > cruise_trim.phi


def test_descending_trim(vehicle, cruise_trim):
    t = vehicle.trim(8000.0, 80000.0, flight_path_angle=-0.005)
    assert_equilibrium(vehicle, t, -0.005)
    assert t.phi < cruise_trim.phi


# --- limits ---------------------------------------------------------------------------------

def test_trim_fails_when_the_elevator_limit_is_below_the_trim_value(vehicle, cruise_trim):
    tight = vehicle.with_overrides(delta_e_max_deg=5.0)
    assert math.degrees(cruise_trim.delta_e) > 5.0
    with pytest.raises(TrimError, match="elevator"):
        tight.trim(8000.0, 80000.0)
    unchecked = tight.trim(8000.0, 80000.0, check_limits=False)
    np.testing.assert_allclose(unchecked.control, cruise_trim.control, rtol=1e-9)


def test_trim_fails_when_phi_limits_exclude_the_trim_value(vehicle, cruise_trim):
    with pytest.raises(TrimError, match="fuel"):
        vehicle.with_overrides(phi_min=0.5).trim(8000.0, 80000.0)
    with pytest.raises(TrimError):
        vehicle.with_overrides(phi_max=0.9 * cruise_trim.phi).trim(8000.0, 80000.0)


def test_trim_error_is_a_package_error():
    from hyperftc.errors import HyperftcError

    assert issubclass(TrimError, HyperftcError) and issubclass(StateError, HyperftcError)


# --- bad conditions ----------------------------------------------------------------------------

@pytest.mark.parametrize("velocity, altitude", [
    (-8000.0, 80000.0), (0.0, 80000.0), (float("nan"), 80000.0), (float("inf"), 80000.0),
    (8000.0, float("nan")), (100.0, 80000.0), (1e6, 80000.0),
    (8000.0, 1e7), (8000.0, 0.0), (8000.0, -1000.0),
])
def test_bad_flight_conditions_raise_state_error(vehicle, velocity, altitude):
    with pytest.raises(StateError):
        vehicle.trim(velocity, altitude)


@pytest.mark.parametrize("gamma", [float("nan"), 1.0, -0.8])
def test_bad_flight_path_angle_raises_state_error(vehicle, gamma):
    with pytest.raises(StateError):
        vehicle.trim(8000.0, 80000.0, gamma)


def test_non_number_condition_raises_state_error(vehicle):
    with pytest.raises(StateError):
        vehicle.trim("8000", 80000.0)


# --- the drag constant --------------------------------------------------------------------

def test_printed_and_parker_drag_constants_both_trim(vehicle, cruise_trim):
    parker = vehicle.with_overrides(CD_0=0.010131)
    t = parker.trim(8000.0, 80000.0)
    assert_equilibrium(parker, t)
    assert t.phi > cruise_trim.phi
    # more drag is met by more thrust: about qbar S dC_D^0 more, supplied by phi (eq. 2)
    f0 = vehicle.forces(cruise_trim.state, cruise_trim.control)
    f1 = parker.forces(t.state, t.control)
    qS = vehicle.dynamic_pressure(8000.0, 80000.0) * vehicle.params.S
    extra = qS * (0.010131 - (-0.01988))
    assert f1.D - f0.D == pytest.approx(extra, rel=0.1)
    assert f1.T - f0.T == pytest.approx(extra, rel=0.1)
    assert 7.0 < math.degrees(t.delta_e) < 13.0  # the elevator trim barely moves


def test_h0_is_a_parameter(vehicle):
    # Parker's pairing (rho0 at 85,000 ft) means denser air at 80,000 ft: less elevator
    t80 = vehicle.trim(8000.0, 80000.0)
    t85 = vehicle.with_overrides(h0=85000.0).trim(8000.0, 80000.0)
    assert t85.delta_e < t80.delta_e
    # and flying 5,000 ft higher with h0 = 85,000 ft is the same flight as the default
    t_same = vehicle.with_overrides(h0=85000.0).trim(8000.0, 85000.0)
    np.testing.assert_allclose(t_same.control, t80.control, rtol=1e-8)
    assert t_same.alpha == pytest.approx(t80.alpha, rel=1e-8)


def test_compiled_residual_is_the_plant_derivatives():
    """The trim's compiled residual is (derivatives at the unknowns - targets) x scales, with
    the state built from (alpha, delta_e, phi, eta_1..3): the plant's own equations."""
    from hyperftc.vehicle.dynamics import derivatives
    from hyperftc.vehicle.model import Vehicle
    from hyperftc.vehicle.parameters import N_STATES, X
    from hyperftc.vehicle.trim import _ROWS, _residual

    p = Vehicle().packed
    rng = np.random.default_rng(5)
    for _ in range(50):
        z = np.array([rng.uniform(-0.05, 0.1), rng.uniform(-0.3, 0.3), rng.uniform(0.05, 1.0),
                      *rng.normal(0, 0.5, 3)])
        V, h, g = rng.uniform(7000, 11000), rng.uniform(75000, 105000), rng.uniform(-0.05, 0.05)
        target, scale = rng.normal(size=6), rng.uniform(0.1, 10, 6)
        x = np.zeros(N_STATES)
        x[X.V], x[X.h], x[X.gamma], x[X.theta] = V, h, g, z[0] + g
        x[X.eta1], x[X.eta2], x[X.eta3] = z[3:]
        want = (derivatives(x, np.array([z[2], z[1]]), p)[_ROWS] - target) * scale
        got = np.empty(6)
        _residual(z, V, h, g, p, target, scale, np.empty(N_STATES), np.empty(N_STATES), got)
        np.testing.assert_array_equal(got, want)


def test_compiled_newton_step_is_central_differences_of_the_residual():
    """The polish's compiled residual and Jacobian are the residual at z and, column by
    column, (r(z + 1e-7 e_j) - r(z - 1e-7 e_j)) / 2e-7 of the residual itself, to the bit."""
    from hyperftc.vehicle.model import Vehicle
    from hyperftc.vehicle.parameters import N_STATES
    from hyperftc.vehicle.trim import _residual, _residual_and_jacobian

    p = Vehicle().packed
    rng = np.random.default_rng(6)
    wx, wd = np.empty(N_STATES), np.empty(N_STATES)
    for _ in range(20):
        z = np.array([rng.uniform(-0.05, 0.1), rng.uniform(-0.3, 0.3), rng.uniform(0.05, 1.0),
                      *rng.normal(0, 0.5, 3)])
        args = (rng.uniform(7000, 11000), rng.uniform(75000, 105000), rng.uniform(-0.05, 0.05),
                p, rng.normal(size=6), rng.uniform(0.1, 10, 6), wx, wd)

        def res(v):
            out = np.empty(6)
            _residual(v, *args[:3], *args[3:], out)
            return out

        want = np.empty((6, 6))
        for j in range(6):
            dz = np.zeros(6)
            dz[j] = 1e-7
            want[:, j] = (res(z + dz) - res(z - dz)) / 2e-7
        r, J = np.empty(6), np.empty((6, 6))
        _residual_and_jacobian(z, *args, r, J, *(np.empty(6) for _ in range(4)))
        np.testing.assert_array_equal(r, res(z))
        np.testing.assert_array_equal(J, want)
        assert np.all(np.isfinite(J)) and np.abs(J).max() > 0
