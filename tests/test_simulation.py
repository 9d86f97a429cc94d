"""The closed-loop simulator (``hyperftc.simulate``, the compiled loop, results, batches).

====================  ===================================================================
Case                  What it verifies
====================  ===================================================================
open-loop RK4         controller "open-loop" from the cruise trim, perturbed by a 0.01 deg
                      elevator bias, 1 s: every state of the compiled loop equals
                      solve_ivp (DOP853, rtol = atol = 1e-10) at every 0.01 s sample within
                      a tolerance set by RK4's error at n_sub = 2; the error falls by
                      ~16x (4th order) each time n_sub doubles (1, 2, 4); the default
                      n_sub (whatever it is) stays within 1e-5 (rigid) / 1e-2 (elastic)
closed-loop replay    PID and L1, cruise, 20 % elevator loss at 1 s: from the loop's state at
                      each sample in t = 2..5 s, solve_ivp over one sample with the recorded
                      applied controls held reproduces the loop's next state (the loop
                      integrates exactly what it records); the error falls ~16x per n_sub
                      doubling.  (A replay chained over seconds is not a test: the open-loop
                      plant's unstable short-period pole, ~5 1/s, amplifies any
                      difference by e^(5 t).)
compiled vs Python    pid and l1 with loss/bias/stuck faults and noise, 0.5 s:
                      simulate(compiled=False) equals the compiled run to round-off
divergence            stuck:elevator:-15@1 with PID: status "diverged", reason, t_end < duration,
                      Dataset of t_end/dt + 1 rows, last state finite, its controls,
                      effectiveness and controller log NaN (no controller sample there);
                      the bounds of SimOptions (h error, V error, model range) each stop a
                      run with their reason; check_state returns every STATUS code
netCDF                save/load round trip: identical variables, attributes, config and
                      metrics JSON; a missing folder, a folder as target, a missing or
                      non-netCDF file raise ConfigError; a failing write leaves the old
                      file intact and no temporary file behind
Dataset contents      variables, units, attributes; time = k dt; refs = scenario(t);
                      error columns; SimOptions defaults (bounds, no actuator dynamics)
nominal, 500 s        PID and L1, cruise and manoeuvre, no fault: status ok, max|V_e| < 0.6
                      ft/s, max|h_e| < 1 ft; manoeuvre flight-path peak in 0.013-0.017 rad,
                      back to ~0 at the end (paper: 0.6 ft/s, 0.06 ft, ~0.015 rad)
fault response        cruise, loss:elevator:N@50, N = 0.1, 0.3: the PID's steady altitude error
                      (P-only pitch loop) grows with N; L1's stays below 1 ft after 30 s;
                      L1's sigma_Q is ~0 before the onset and converges to about -N
bad input             unknown scenario/controller, bad controller parameters, malformed
                      faults, loss outside [0, 1], onset after the run, bad duration/dt, a
                      duration not a multiple of dt, noise on an unknown state or negative,
                      bad SimOptions, a flight condition outside the model: ConfigError /
                      FaultSpecError / StateError (all HyperftcError)
determinism           same inputs and seed (noise on Q) give identical Datasets; seeds differ
batch                 run_cases with workers=2 equals workers=1 (ok, diverged, noisy cases)
                      and run_case's metrics equal those of simulate()
====================  ===================================================================
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import hyperftc
from hyperftc.errors import ConfigError, FaultSpecError, HyperftcError, StateError
from hyperftc.scenarios import cruise, get_scenario
from hyperftc.simulation import Case, loop, run_case, run_cases
from hyperftc.simulation.metrics import METRIC_NAMES
from hyperftc.simulation.simulate import SimOptions, load, save, simulate
from hyperftc.simulation.simulate import run_metrics as metrics
from hyperftc.vehicle import Vehicle
from hyperftc.vehicle.parameters import STATE_NAMES

DT = 0.01
RIGID = slice(0, 7)  # V, h, gamma, theta, Q, eta1, eta1_dot (eta1 is a slow mode)
OMEGA = {"eta2": 53.92, "eta3": 109.1}


def states(ds) -> np.ndarray:
    return np.stack([ds[n].values for n in STATE_NAMES], axis=1)


def applied(ds) -> np.ndarray:
    return np.stack([ds["phi_applied"].values, ds["delta_e_applied"].values], axis=1)


def rk4_local_bound(omega: float, n_sub: int) -> float:
    """RK4's relative error over one sample for an oscillation at omega: n_sub (omega h)^5/120."""
    h = DT / n_sub
    return n_sub * (omega * h) ** 5 / 120.0


def relative_errors(err: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Max abs error per state over the max excursion of that state."""
    return err.max(axis=0) / np.maximum(scale, 1e-300)


def check_rk4_tolerance(rel: np.ndarray, n_sub: int) -> None:
    """Rigid states: 10x the bound of the slowest elastic mode (they are driven by it);
    elastic modes 2 and 3: 3x their own bound."""
    assert np.all(rel[RIGID] < 10 * rk4_local_bound(21.17, n_sub) + 1e-9), rel
    assert np.all(rel[7:9] < 3 * rk4_local_bound(OMEGA["eta2"], n_sub)), rel
    assert np.all(rel[9:11] < 3 * rk4_local_bound(OMEGA["eta3"], n_sub)), rel


@pytest.fixture(scope="module")
def vehicle():
    return Vehicle()


# ----------------------------------------------------------------------------- integration

def open_loop_errors(vehicle, n_sub):
    ds = simulate("cruise", "open-loop", faults=["bias:elevator:0.01@0"], duration=1.0,
                  options=SimOptions(n_sub=n_sub))
    assert ds.attrs["status"] == "ok"
    xs = states(ds)
    u = applied(ds)
    assert np.all(u == u[0])  # held trim + bias
    t = ds.time.values
    sol = solve_ivp(lambda _t, x: vehicle.derivatives(x, u[0]), (0.0, t[-1]), xs[0],
                    method="DOP853", rtol=1e-10, atol=1e-10, t_eval=t)
    assert sol.success
    scale = np.abs(sol.y.T - xs[0]).max(axis=0)
    return relative_errors(np.abs(sol.y.T - xs), scale), scale


def assert_fourth_order(errs: dict) -> None:
    """~16x smaller per halving of the step (4th order).  At n_sub = 1 the 109 rad/s mode
    has omega h = 1.09, outside the asymptotic range: its first ratio is only ~6."""
    for a, b in ((1, 2), (2, 4)):
        ratio = errs[a] / errs[b]
        assert np.all(ratio[:9] > 10.0), (a, b, ratio)
        assert np.all(ratio[9:] > (5.0 if a == 1 else 10.0)), (a, b, ratio)
        assert np.all(ratio < 40.0), (a, b, ratio)


def test_open_loop_rk4_against_dop853(vehicle):
    errs = {}
    for n in (1, 2, 4):
        errs[n], scale = open_loop_errors(vehicle, n)
    assert np.all(scale > 0)  # every state moves
    assert scale[3] > math.radians(0.1)  # a real pitch motion, not round-off
    # n_sub = 2, global error over 100 samples, relative to each state's excursion
    rel2 = errs[2]
    assert np.all(rel2[RIGID] < 1e-6), rel2
    assert np.all(rel2[7:9] < 1e-4), rel2
    assert np.all(rel2[9:] < 1e-3), rel2
    assert_fourth_order(errs)


def test_default_n_sub_is_accurate(vehicle):
    """Whatever the default sub-step count, it integrates the plant within 1e-5 (rigid
    states) and 1e-2 (elastic modes) of DOP853 over the 1 s open-loop check case."""
    rel, _ = open_loop_errors(vehicle, SimOptions().n_sub)
    assert np.all(rel[RIGID] < 1e-5), rel
    assert np.all(rel < 1e-2), rel


def replay_errors(vehicle, controller, n_sub, t_from=2.0, t_to=5.0):
    ds = simulate("cruise", controller, faults=["loss:elevator:0.2@1"], duration=t_to,
                  options=SimOptions(n_sub=n_sub))
    assert ds.attrs["status"] == "ok"
    xs, U, t = states(ds), applied(ds), ds.time.values
    ks = np.flatnonzero((t >= t_from - 1e-9) & (t < t_to - 1e-9))
    err = np.zeros((ks.size, xs.shape[1]))
    for j, k in enumerate(ks):
        u = U[k]
        sol = solve_ivp(lambda _t, x: vehicle.derivatives(x, u), (t[k], t[k + 1]), xs[k],
                        method="DOP853", rtol=1e-10, atol=1e-10)
        err[j] = np.abs(sol.y[:, -1] - xs[k + 1])
    scale = np.abs(xs - xs[0]).max(axis=0)
    return relative_errors(err, scale), ds


@pytest.mark.parametrize("controller", ["pid", "l1-paper"])
def test_closed_loop_replay_of_recorded_controls(vehicle, controller):
    rel, ds = replay_errors(vehicle, controller, 2)
    # the fault makes the loop work: the elevator moves by more than a degree
    assert np.ptp(np.degrees(ds.delta_e_applied.values)) > 1.0
    check_rk4_tolerance(rel, 2)


def test_closed_loop_error_shrinks_with_n_sub(vehicle):
    errs = {n: replay_errors(vehicle, "pid", n, t_from=2.0, t_to=3.0)[0] for n in (1, 2, 4)}
    for n, rel in errs.items():
        check_rk4_tolerance(rel, n)
    assert_fourth_order(errs)


# ----------------------------------------------------------------------------- compiled vs Python

@pytest.mark.parametrize("controller", ["pid", "l1-paper"])
def test_compiled_and_pure_python_agree(controller):
    kw = dict(faults=["loss:elevator:0.3@0.2", "bias:phi:0.02@0.1-0.3", "stuck:elevator@0.4"],
              duration=0.5, noise={"Q": 1e-4, "V": 0.01}, seed=11)
    a = simulate("cruise", controller, **kw)
    b = simulate("cruise", controller, compiled=False, **kw)
    assert set(a.data_vars) == set(b.data_vars)
    for name in a.data_vars:
        np.testing.assert_allclose(b[name].values, a[name].values, rtol=1e-12, atol=1e-15,
                                   err_msg=name)
    ma, mb = hyperftc.run_metrics(a), hyperftc.run_metrics(b)
    assert ma.keys() == mb.keys()
    for k in ma:
        if isinstance(ma[k], float):
            assert ma[k] == pytest.approx(mb[k], rel=1e-12, abs=1e-15), k
        else:
            assert ma[k] == mb[k], k
    assert {k: v for k, v in a.attrs.items() if k != "metrics"} == \
        {k: v for k, v in b.attrs.items() if k != "metrics"}
    assert np.ptp(a.delta_e_cmd.values) > 0 and np.ptp(a.ctrl_Q_cmd.values) > 0


# ----------------------------------------------------------------------------- divergence

def test_stuck_elevator_diverges_and_keeps_the_data():
    duration = 20.0
    ds = simulate("cruise", "pid", faults=["stuck:elevator:-15@1"], duration=duration)
    assert ds.attrs["status"] == "diverged"
    reasons = {r for s, r in loop.STATUS.values() if s == "diverged"}
    assert ds.attrs["reason"] in reasons
    t_end = ds.attrs["t_end"]
    assert 1.0 < t_end < duration
    assert ds.time.size == round(t_end / DT) + 1
    assert ds.time.values[-1] == pytest.approx(t_end)
    x = states(ds)
    assert np.all(np.isfinite(x))  # the state that failed the check is kept, finite
    last = ds.isel(time=-1)
    assert all(math.isnan(float(last[n])) for n in ("phi_cmd", "phi_applied", "delta_e_cmd",
                                                     "delta_e_position", "delta_e_applied"))
    assert np.all(np.isfinite(ds.delta_e_applied.values[:-1]))
    # no controller sample there: its internals and the effectiveness are flagged too
    ctrl = [n for n in ds.data_vars if n.startswith("ctrl_")]
    assert ctrl and all(math.isnan(float(last[n])) for n in ctrl)
    assert all(np.all(np.isfinite(ds[n].values[:-1])) for n in ctrl)
    assert math.isnan(float(last.elevator_effectiveness))
    # the fault really acted until then
    t = ds.time.values
    assert np.all(ds.delta_e_position.values[(t >= 1.0)][:-1] == pytest.approx(math.radians(-15)))
    m = metrics(ds)
    assert m["status"] == "diverged" and m["completed"] is False and m["t_end"] == t_end
    if ds.attrs["reason"] == "angle of attack beyond the bound":
        assert abs(float(last.alpha)) > math.radians(SimOptions().alpha_max_deg)


@pytest.mark.parametrize("faults,options,reason", [
    (["loss:elevator:0.3@1"], SimOptions(h_error_max=5.0), "altitude error beyond the bound"),
    (["bias:phi:0.3@1"], SimOptions(V_error_max=0.5), "velocity error beyond the bound"),
])
def test_divergence_bounds_of_sim_options(faults, options, reason):
    ds = simulate("cruise", "pid", faults=faults, duration=30.0, options=options)
    assert (ds.attrs["status"], ds.attrs["reason"]) == ("diverged", reason)
    assert ds.attrs["t_end"] < 30.0


def test_divergence_at_the_edge_of_the_angle_domain():
    # with every error bound wide open, the open-loop pitch divergence is stopped by the
    # model's angle domain (45 deg), with finite data up to the failing state
    wide = SimOptions(alpha_max_deg=45.0, h_error_max=1e12, V_error_max=1e12)
    ds = simulate("cruise", "open-loop", faults=["bias:elevator:0.01@0"], duration=60.0, options=wide)
    assert (ds.attrs["status"], ds.attrs["reason"]) == ("diverged", "angle of attack beyond the bound")
    assert abs(float(ds.alpha[-1])) > math.radians(45.0) > abs(float(ds.alpha[-2]))
    assert np.all(np.isfinite(ds.V.values)) and np.all(np.isfinite(ds.h.values))
    with pytest.raises(ConfigError, match="alpha_max_deg"):
        SimOptions(alpha_max_deg=60.0)


def test_check_state_codes(vehicle):
    p = vehicle.packed
    bounds = SimOptions().bounds()
    trim = vehicle.trim(8000.0, 80000.0)
    ref = np.array([8000.0, 0.0, 80000.0, 0.0, 0.0])
    assert loop.check_state(trim.state, ref, p, bounds) == 0
    cases = {1: (0, math.nan), 2: (3, math.radians(25.0)), 3: (1, 86000.0), 4: (0, 10500.0)}
    for code, (i, v) in cases.items():
        x = trim.state.copy()
        x[i] = v
        assert loop.check_state(x, ref, p, bounds) == code
        assert loop.STATUS[code][0] == "diverged"
    far = SimOptions(h_error_max=1e9, V_error_max=1e9).bounds()
    x = trim.state.copy()
    x[0] = 30000.0
    assert loop.check_state(x, ref, p, far) == 5
    x = trim.state.copy()
    x[1] = 1e6
    assert loop.check_state(x, ref, p, far) == 6
    x = trim.state.copy()
    x[2] = x[3] = math.radians(46.0)  # climbing at 46 deg with alpha = 0
    assert loop.check_state(x, ref, p, far) == 8
    x[2] = x[3] = math.radians(44.0)
    assert loop.check_state(x, ref, p, far) == 0
    assert loop.STATUS[0] == ("ok", "completed")
    assert loop.STATUS[7][1] == "non-finite control command"


# ----------------------------------------------------------------------------- Dataset, netCDF

@pytest.fixture(scope="module")
def short_run():
    return simulate("maneuver", "l1-paper", faults=["loss:elevator:0.2@0.5"], duration=2.0,
                    noise={"Q": 1e-4}, seed=5)


def test_dataset_contents(short_run):
    ds = short_run
    t = ds.time.values
    np.testing.assert_array_equal(t, np.arange(201) * DT)
    for name in (*STATE_NAMES, "alpha", "V_ref", "V_ref_dot", "h_ref", "h_ref_dot", "h_ref_ddot",
                 "V_error", "h_error", "phi_cmd", "phi_position", "phi_applied", "delta_e_cmd",
                 "delta_e_position", "delta_e_applied", "phi_effectiveness",
                 "elevator_effectiveness", "ctrl_sigma_Q", "ctrl_Q_cmd"):
        assert name in ds and ds[name].dims == ("time",)
    np.testing.assert_array_equal(np.stack([ds[n].values for n in ("V_ref", "V_ref_dot", "h_ref",
                                                                   "h_ref_dot", "h_ref_ddot")], 1),
                                  get_scenario("maneuver")(t))
    np.testing.assert_array_equal(ds.V_error.values, ds.V.values - ds.V_ref.values)
    np.testing.assert_array_equal(ds.h_error.values, ds.h.values - ds.h_ref.values)
    np.testing.assert_array_equal(ds.alpha.values, ds.theta.values - ds.gamma.values)
    assert ds.V.attrs["units"] == "ft/s" and ds.h.attrs["units"] == "ft"
    assert ds.delta_e_applied.attrs["units"] == "rad" and ds.time.attrs["units"] == "s"
    for key in ("status", "reason", "t_end", "hyperftc_version", "config", "metrics", "phi_min",
                "phi_max", "delta_e_min", "delta_e_max", "trim_alpha", "trim_phi", "trim_delta_e"):
        assert key in ds.attrs
    assert (ds.attrs["status"], ds.attrs["reason"], ds.attrs["t_end"]) == ("ok", "completed", 2.0)
    assert ds.attrs["delta_e_max"] == pytest.approx(math.radians(20.0))
    assert (ds.attrs["phi_min"], ds.attrs["phi_max"]) == (0.05, 1.5)
    cfg = hyperftc.run_config(ds)
    assert cfg["scenario"] == "maneuver" and cfg["controller"]["name"] == "l1-paper"
    assert cfg["faults"] == ["loss:elevator:0.2@0.5"] and cfg["dt"] == DT and cfg["seed"] == 5
    assert cfg["options"]["n_sub"] == SimOptions().n_sub and cfg["noise"] == {"Q": 1e-4}
    m = metrics(ds)
    assert set(m) == set(METRIC_NAMES)
    assert m["max_abs_velocity_error"] == pytest.approx(np.abs(ds.V_error.values).max())
    assert m["max_abs_altitude_error"] == pytest.approx(np.abs(ds.h_error.values).max())


def test_sim_options_defaults():
    o = SimOptions()
    assert isinstance(o.n_sub, int) and o.n_sub >= 1  # accuracy: test_default_n_sub_is_accurate
    assert (o.alpha_max_deg, o.h_error_max, o.V_error_max) == (20.0, 5000.0, 2000.0)
    assert (o.phi_rate_limit, o.elevator_rate_limit_dps, o.phi_time_constant,
            o.elevator_time_constant) == (0.0, 0.0, 0.0, 0.0)
    pr = Vehicle().params
    np.testing.assert_allclose(o.bounds(), [math.radians(20.0), 5000.0, 2000.0, 0.5 * pr.V_min,
                                            1.5 * pr.V_max, pr.h_min - 20000.0, pr.h_max + 20000.0])


def test_netcdf_round_trip(short_run, tmp_path):
    path = tmp_path / "run.nc"
    save(short_run, path)
    back = load(path)
    assert back.identical(short_run)
    assert set(back.data_vars) == set(short_run.data_vars)
    assert back.attrs == short_run.attrs
    assert hyperftc.run_config(back) == hyperftc.run_config(short_run)
    assert metrics(back) == metrics(short_run)
    assert os.listdir(tmp_path) == ["run.nc"]


def test_netcdf_errors(short_run, tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        save(short_run, tmp_path / "missing" / "run.nc")
    (tmp_path / "adir").mkdir()
    with pytest.raises(ConfigError):
        save(short_run, tmp_path / "adir")
    with pytest.raises(ConfigError, match="not found"):
        load(tmp_path / "nothing.nc")
    junk = tmp_path / "junk.nc"
    junk.write_text("not a netCDF file\n")
    from hyperftc.errors import DataError

    with pytest.raises(DataError, match="junk.nc"):  # a damaged result file: DataError, one line
        load(junk)


def test_netcdf_write_is_atomic(short_run, tmp_path, monkeypatch):
    import xarray as xr

    path = tmp_path / "run.nc"
    save(short_run, path)
    before = path.read_bytes()

    import hyperftc.fileio as fileio

    real_write = os.write

    def failing(fd, data):  # half the bytes reach the file, then the disk is full
        n = real_write(fd, bytes(data)[: max(1, len(data) // 2)])
        if n:
            raise OSError(28, "No space left on device")
        return n

    assert xr  # the Dataset is encoded in memory; the disk fills while its bytes are written
    monkeypatch.setattr(fileio.os, "write", failing)
    with pytest.raises(ConfigError, match="(?i)no space left"):
        save(short_run, path)
    with pytest.raises(ConfigError):
        save(short_run, tmp_path / "new.nc")
    monkeypatch.undo()
    assert sorted(os.listdir(tmp_path)) == ["run.nc"]  # no partial or temporary file
    assert path.read_bytes() == before
    assert load(path).identical(short_run)


# ----------------------------------------------------------------------------- nominal runs

@pytest.fixture(scope="module")
def nominal_runs():
    return {(s, c): simulate(s, c, duration=500.0) for s in ("cruise", "maneuver")
            for c in ("pid", "l1-paper")}


@pytest.mark.parametrize("scenario", ["cruise", "maneuver"])
@pytest.mark.parametrize("controller", ["pid", "l1-paper"])
def test_nominal_500_s(nominal_runs, scenario, controller):
    ds = nominal_runs[scenario, controller]
    m = metrics(ds)
    assert ds.attrs["status"] == "ok" and ds.attrs["t_end"] == 500.0 and ds.time.size == 50001
    assert m["max_abs_velocity_error"] < 0.6  # paper (manoeuvre, PID): 0.6 ft/s
    assert m["max_abs_altitude_error"] < 1.0  # paper: 0.06 ft (manoeuvre), 0.05 ft (level)
    assert m["max_abs_alpha_deg"] < 5.0
    if scenario == "maneuver":
        assert 0.013 < m["max_abs_flight_path_angle"] < 0.017  # paper: ~0.015 rad
        assert abs(ds.gamma.values[-1]) < 1e-4  # "finally returns to 0"
        assert ds.V.values[-1] == pytest.approx(10000.0, abs=0.1)
        assert ds.h.values[-1] == pytest.approx(100000.0, abs=0.1)
        assert m["phi_effort_rms"] > 0.05  # fuel contributes a lot in the manoeuvre
    else:
        assert m["max_abs_flight_path_angle"] < 1e-6


# ----------------------------------------------------------------------------- fault response

@pytest.fixture(scope="module")
def loss_runs():
    return {(c, n): simulate("cruise", c, faults=[f"loss:elevator:{n}@50"], duration=120.0)
            for c in ("pid", "l1-paper") for n in (0.1, 0.3)}


def test_pid_steady_altitude_error_grows_with_the_loss(loss_runs):
    steady = {}
    for n in (0.1, 0.3):
        ds = loss_runs["pid", n]
        assert ds.attrs["status"] == "ok"
        t, he = ds.time.values, ds.h_error.values
        assert np.all(np.abs(he[t < 50]) < 1e-6)  # nothing before the onset
        late = he[t >= 90]
        assert np.ptp(late) < 0.05 * np.abs(late).mean()  # settled: a steady offset
        steady[n] = float(np.abs(late).mean())
    assert steady[0.1] > 1.0
    assert steady[0.3] > 2.0 * steady[0.1]


@pytest.mark.parametrize("n", [0.1, 0.3])
def test_l1_holds_altitude_and_estimates_the_loss(loss_runs, n):
    ds = loss_runs["l1-paper", n]
    assert ds.attrs["status"] == "ok"
    t, he, sig = ds.time.values, ds.h_error.values, ds.ctrl_sigma_Q.values
    assert np.abs(he[t >= 80]).max() < 1.0  # "< a few ft after 30 s"
    assert np.abs(he).max() < 5.0
    assert np.abs(he[t >= 80]).max() < 0.1 * np.abs(loss_runs["pid", n].h_error.values[t >= 80]).min()
    assert np.abs(sig[t < 50]).max() < 1e-6
    assert abs(sig[-1] + n) < 0.05  # sigma_2 = -n for a loss n
    assert abs(sig[t >= 60].mean() + n) < 0.05
    assert np.abs(sig[(t >= 50.5) & (t < 52)]).max() > 0.5 * n  # it moves right after onset


# ----------------------------------------------------------------------------- bad input

@pytest.mark.parametrize("kwargs,exc", [
    (dict(scenario="moon-landing"), ConfigError),
    (dict(controller="mpc"), ConfigError),
    (dict(controller={"name": "pid", "bogus": 1}), ConfigError),
    (dict(controller={"name": "pid", "velocity_gains": (1.0, -1.0, 0.0)}), ConfigError),
    (dict(controller={"name": "l1-paper", "law": "magic"}), ConfigError),
    (dict(faults=["loss:elevator"]), FaultSpecError),
    (dict(faults=["loss-elevator-0.3"]), FaultSpecError),
    (dict(faults=["loss:elevator:1.2@1"]), FaultSpecError),
    (dict(faults=["loss:elevator:-0.2@1"]), FaultSpecError),
    (dict(faults=["loss:elevator:0.2@5"]), FaultSpecError),  # after the end of a 2 s run
    (dict(duration=-1.0), ConfigError),
    (dict(duration=0.0), ConfigError),
    (dict(duration=math.nan), ConfigError),
    (dict(duration=True), ConfigError),
    (dict(dt=0.0), ConfigError),
    (dict(dt=-0.01), ConfigError),
    (dict(duration=1.005), ConfigError),  # not a whole number of samples
    (dict(duration=1.0, dt=0.03), ConfigError),
    (dict(noise={"X": 1.0}), ConfigError),
    (dict(noise={"Q": -1.0}), ConfigError),
    (dict(scenario=cruise(altitude=1e7)), StateError),
    (dict(scenario=cruise(velocity=50000.0)), StateError),
])
def test_bad_input_raises_package_errors(kwargs, exc):
    args = dict(scenario="cruise", controller="pid", duration=2.0)
    args.update(kwargs)
    with pytest.raises(exc) as info:
        simulate(**args)
    assert isinstance(info.value, HyperftcError)


@pytest.mark.parametrize("kwargs", [dict(n_sub=0), dict(n_sub=1.5), dict(alpha_max_deg=math.nan),
                                    dict(h_error_max=-1.0), dict(elevator_rate_limit_dps=math.inf)])
def test_bad_sim_options(kwargs):
    with pytest.raises(ConfigError):
        SimOptions(**kwargs)


# ----------------------------------------------------------------------------- determinism

def test_same_seed_same_dataset_different_seed_differs():
    kw = dict(faults=["loss:elevator:0.3@0.5"], duration=2.0, noise={"Q": 1e-4})
    a = simulate("cruise", "l1-paper", seed=42, **kw)
    b = simulate("cruise", "l1-paper", seed=42, **kw)
    c = simulate("cruise", "l1-paper", seed=43, **kw)
    assert a.identical(b)
    assert not np.array_equal(a.Q.values, c.Q.values)
    assert not np.array_equal(a.delta_e_cmd.values, c.delta_e_cmd.values)
    d = simulate("cruise", "l1-paper", faults=kw["faults"], duration=2.0)
    e = simulate("cruise", "l1-paper", faults=kw["faults"], duration=2.0)
    assert d.identical(e)  # no noise: deterministic without a seed


# ----------------------------------------------------------------------------- batch

BATCH = [
    Case(scenario="cruise", controller="pid", faults=("loss:elevator:0.3@1",), duration=3.0),
    Case(scenario="cruise", controller="l1-paper", faults=("loss:elevator:0.3@1",), duration=3.0),
    Case(scenario="cruise", controller="pid", faults=("stuck:elevator:-15@1",), duration=3.0),
    Case(scenario="maneuver", controller="l1-paper", duration=2.0, noise={"Q": 1e-4}, seed=9),
    Case(scenario="cruise", controller={"name": "l1-paper", "compensation": "adaptive"},
         faults=("bias:phi:0.05@0.5",), duration=2.0),
]


def same(a: dict, b: dict) -> bool:
    if a.keys() != b.keys():
        return False
    for k in a:
        x, y = a[k], b[k]
        if isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y):
            continue
        if x != y:
            return False
    return True


def test_run_cases_parallel_equals_serial():
    serial = run_cases(BATCH, workers=1)
    parallel = run_cases(BATCH, workers=2, chunk_size=1)
    assert len(serial) == len(parallel) == len(BATCH)
    for s, p, case in zip(serial, parallel, BATCH):
        assert s["key"] == case.key()
        assert same(s, p), (s, p)
    assert [r["status"] for r in serial] == ["ok", "ok", "diverged", "ok", "ok"]


def test_run_case_matches_simulate():
    case = BATCH[3]
    r = run_case(case)
    ds = simulate(case.scenario, case.controller, duration=case.duration, noise=dict(case.noise),
                  seed=case.seed)
    m = metrics(ds)
    assert same({k: r[k] for k in m}, m)
    assert r["reason"] == ds.attrs["reason"]
    with pytest.raises(ConfigError):
        run_case({"scenario": "cruise", "flavour": "x"})


def test_plant_step_limit():
    from hyperftc.simulation.simulate import max_plant_step

    params = Vehicle().params
    limit, why = max_plant_step(params)
    assert limit == pytest.approx(2.8 / params.omega3) and "elastic" in why
    with pytest.raises(ConfigError, match="plant step"):
        simulate("cruise", "pid", duration=1.0, dt=0.05)
    ds = simulate("cruise", "pid", duration=1.0, dt=0.05, options=SimOptions(n_sub=2))
    assert ds.attrs["status"] == "ok"
    # a thin atmosphere model makes the density series the binding limit
    thin = Vehicle(params.replace(hs=5000.0))
    assert "density" in max_plant_step(thin.params)[1]


# ----------------------------------------------------------------------------- metrics

def test_hf_content_against_a_synthetic_signal():
    from hyperftc.simulation.metrics import _linear_fit, hf_content

    dt = 0.01
    t = np.arange(50001) * dt
    slow, fast = 0.3 * np.sin(2.0 * t), 0.1 * np.sin(40.0 * t)
    s = 5.0 + 0.02 * t + slow + fast  # the ramp must not count
    k = np.arange(s.size)
    np.testing.assert_allclose(_linear_fit(s), np.polyval(np.polyfit(k, s, 1), k), atol=1e-12)
    frac, rms = hf_content(s, dt, 15.0)
    assert rms == pytest.approx(0.1 / math.sqrt(2.0), rel=2e-3)
    assert frac == pytest.approx(0.1**2 / (0.1**2 + 0.3**2), rel=5e-3)
    assert hf_content(s[:5], dt, 15.0) == (0.0, 0.0)


def test_metrics_window_and_nan_rows():
    from hyperftc.simulation.metrics import compute_metrics

    n = 1001
    t = np.arange(n) * 0.01
    xs = np.zeros((n, 11))
    xs[:, 0] = 8000.0
    xs[:, 1] = 80000.0
    xs[:100, 1] += 50.0  # an altitude error before t = 1 s only
    xs[500, 1] += 3.0
    refs = np.zeros((n, 5))
    refs[:, 0], refs[:, 2] = 8000.0, 80000.0
    us = np.zeros((n, 6))
    us[-1] = np.nan  # a diverged run's last row
    lims = (0.05, 1.5, -0.35, 0.35)
    m0 = compute_metrics(t, xs, us, refs, "diverged", lims)
    m1 = compute_metrics(t, xs, us, refs, "diverged", lims, settling_time=1.0)
    assert m0["max_abs_altitude_error"] == 50.0 and m1["max_abs_altitude_error"] == 3.0
    assert m1["rms_altitude_error"] == pytest.approx(3.0 / math.sqrt(n - 100))
    assert m0["elevator_effort_rms_deg"] == 0.0 and math.isfinite(m0["elevator_rate_rms_dps"])
    assert m0["elevator_saturation_fraction"] == 0.0
    far = compute_metrics(t, xs, us, refs, "ok", lims, settling_time=1e6)  # window empty: all rows
    assert far["max_abs_altitude_error"] == 50.0


def test_hf_content_of_a_held_signal_is_zero_not_a_fraction_of_round_off():
    """An elevator held at trim (constant, or on a line, to round-off) has no high-frequency
    content; a tiny but real oscillation on the same level still has its own."""
    from hyperftc.simulation.metrics import hf_content

    k = np.arange(50001)
    held = np.full(k.size, 0.1684) + 1e-17 * np.sin(k * 1.3)  # trim value, round-off ripple
    assert hf_content(held, 0.01, 15.0) == (0.0, 0.0)
    assert hf_content(0.2 + 1e-6 * k, 0.01, 15.0) == (0.0, 0.0)  # a ramp is trend, not content
    real = np.full(k.size, 0.1684) + 1e-9 * np.sin(k * 0.01 * 40.0)  # 40 rad/s, 1e-9 rad
    frac, rms = hf_content(real, 0.01, 15.0)
    assert frac == pytest.approx(1.0, abs=1e-3) and rms == pytest.approx(1e-9 / math.sqrt(2), rel=1e-2)
