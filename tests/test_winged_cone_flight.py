"""Check cases: the winged-cone vehicle flown by the simulator, every controller and study.

=====================  ==================================================================
Case                   What it verifies
=====================  ==================================================================
flight layout          to_flight / from_flight are inverse; the flight layout starts with
                       the flight header (V, h, gamma, theta, Q)
flight equations       the flight-layout derivative is the papers'-layout derivative
                       (itself checked against a transcription of the papers in
                       test_winged_cone.py) mapped: theta_dot = alpha_dot + gamma_dot = q
plant element          the loop's RK4 step on the flight layout agrees with scipy's
                       adaptive integrator on the papers' equations over 2 s
model terms            hyperftc.vehicle.terms dispatches on the packed form: the winged
                       cone's terms reproduce its q_dot and V_dot; the flexible vehicle's
                       are dynamics.control_terms, unchanged
trim held              simulate starts at the published cruise trim and stays there
                       (ideal world, no fault); the Dataset has the flight states, the
                       engine among them, and names the vehicle
every controller       pid, l1, mrac and indi track the vehicle's manoeuvre (ideal world)
                       through a 0.3 elevator loss, and the loss shows in the elevator
what it lacks          a sensor fault, noise or a controller needing elastic states: one
                       line naming what the vehicle lacks
studies                sweep, margins and compare fly it (the runs' trims and records are
                       the winged cone's); the CLI's compare prints its table
=====================  ==================================================================
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import hyperftc
from hyperftc.errors import ConfigError
from hyperftc.simulation.simulate import run_config, run_metrics
from hyperftc.vehicle import dynamics, terms
from hyperftc.vehicle import winged_cone as wc
from hyperftc.vehicle.model import Vehicle, resolve_vehicle
from hyperftc.vehicle.winged_cone import FX, WingedCone, X


@pytest.fixture(scope="module")
def ghv():
    return WingedCone()


def random_flight_states(n, seed):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        x = np.array([rng.uniform(13500, 16500), rng.uniform(-0.05, 0.05), rng.uniform(100000, 120000),
                      rng.uniform(0.0, 0.12), rng.uniform(-0.05, 0.05), rng.uniform(0.05, 1.5),
                      rng.uniform(-0.2, 0.2)])
        out.append((x, np.array([rng.uniform(0.05, 1.5), rng.uniform(-0.2, 0.2)])))
    return out


def test_flight_layout_round_trip(ghv):
    assert wc.FLIGHT_NAMES[:5] == ("V", "h", "gamma", "theta", "Q")
    assert ghv.flight_names == wc.FLIGHT_NAMES and ghv.elastic is False
    for x, _ in random_flight_states(10, 1):
        f = wc.to_flight(x)
        assert f[FX.theta] == pytest.approx(x[X.alpha] + x[X.gamma], rel=1e-15)
        np.testing.assert_allclose(wc.from_flight(f), x, rtol=1e-15, atol=1e-18)


def test_flight_derivative_is_the_papers_mapped(ghv):
    p = ghv.packed
    for x, u in random_flight_states(40, 2):
        d = ghv.derivatives(x, u)
        f = wc.to_flight(x)
        df = np.array(wc.flight_terms(f, u[0], u[1], p, wc.density(f[FX.h], p)))
        expect = wc.to_flight(d)
        expect[FX.theta] = d[X.alpha] + d[X.gamma]  # theta_dot = alpha_dot + gamma_dot
        assert df[FX.theta] == pytest.approx(x[X.q], rel=1e-12)
        np.testing.assert_allclose(df, expect, rtol=1e-10, atol=1e-12)


def test_plant_element_agrees_with_an_adaptive_integrator(ghv):
    tp = ghv.trim()
    x0 = np.array(tp.state)
    u = np.array([tp.beta + 0.05, tp.delta_e + math.radians(0.2)])  # a throttle and elevator step
    sol = solve_ivp(lambda t, y: ghv.derivatives(y, u), (0.0, 2.0), x0, rtol=1e-11, atol=1e-12,
                    method="DOP853")
    f = wc.to_flight(x0)
    tmp = np.empty(7)
    for _ in range(400):  # 2 s of 5 ms steps, in place, as the loop calls it
        wc.rk4_step(f, u, ghv.packed, 0.005, tmp)
    ours = wc.from_flight(f)
    ref = sol.y[:, -1]
    scale = np.array([1.0, 1e-4, 1.0, 1e-4, 1e-4, 1e-4, 1e-4])
    assert np.all(np.abs(ours - ref) <= 1e-6 * np.maximum(np.abs(ref), scale)), ours - ref
    assert abs(ours[X.q]) > 1e-4  # the step moved the vehicle (the check is not vacuous)


def test_model_terms_dispatch_on_the_form(ghv):
    p = ghv.packed
    assert terms.form_of(p) == terms.WINGED_CONE and terms.form_of(Vehicle().packed) == terms.FLEXIBLE
    lo, hi = ghv.params.delta_e_limits
    for x, u in random_flight_states(20, 3):
        f = wc.to_flight(x)
        V0, Vc, Q0, Qc, G0, Ga, de_eq, h_dot = terms.control_terms(f, u[0], lo, hi, p)
        d = ghv.derivatives(x, np.array([x[X.beta], u[1]]))
        assert Q0 + Qc * u[1] == pytest.approx(d[X.q], rel=1e-10, abs=1e-12)
        assert V0 + Vc * x[X.beta] == pytest.approx(d[X.V], rel=1e-10, abs=1e-9)
        assert (G0, h_dot) == pytest.approx((d[X.gamma], d[X.h]), rel=1e-12, abs=1e-15)
        assert de_eq == pytest.approx(min(max(-Q0 / Qc, lo), hi), rel=1e-15)
        assert terms.thrust_pitch(f, p) == 0.0  # no thrust moment
    v = Vehicle()
    tr = v.trim(8000.0, 80000.0)
    lo, hi = v.params.delta_e_limits
    assert terms.control_terms(tr.state, tr.phi, lo, hi, v.packed) == \
        dynamics.control_terms(tr.state, tr.phi, lo, hi, v.packed)


def test_simulate_holds_the_cruise_trim(ghv):
    ds = hyperftc.simulate("cruise", "pid", vehicle=ghv, duration=20.0)
    assert ds.attrs["status"] == "ok"
    tp = ghv.flight_trim(*ghv.cruise)
    for name in wc.FLIGHT_NAMES:
        assert name in ds
        np.testing.assert_allclose(ds[name].values, tp.state[FX[name]], rtol=1e-9, atol=1e-9)
    assert "eta1" not in ds and ds["beta"].attrs["units"] == "1"
    np.testing.assert_allclose(ds["alpha"].values, tp.alpha, rtol=1e-9)
    cfg = run_config(ds)
    assert cfg["vehicle"] == "winged_cone" and cfg["vehicle_overrides"] == {}
    assert ds.attrs["trim_phi"] == pytest.approx(tp.phi) and ds.attrs["trim_alpha"] == pytest.approx(tp.alpha)
    assert math.isnan(run_metrics(ds)["max_abs_eta1"])


@pytest.mark.parametrize("controller", ["pid", "l1", "mrac", "indi"])
def test_every_controller_flies_the_manoeuvre_through_a_loss(ghv, controller):
    ds = hyperftc.simulate("maneuver", controller, ["loss:elevator:0.3@150"], vehicle=ghv)
    assert ds.attrs["status"] == "ok", ds.attrs["reason"]
    assert float(ds["V_ref"][-1]) == pytest.approx(ghv.cruise[0] + 1000.0)
    assert float(ds["h_ref"][-1]) == pytest.approx(ghv.cruise[1] + 10000.0)
    m = run_metrics(ds)
    assert m["max_abs_velocity_error"] < 20.0 and m["max_abs_altitude_error"] < 20.0
    assert float(ds["elevator_effectiveness"][-1]) == pytest.approx(0.7)
    late = ds.sel(time=slice(450, 500))
    np.testing.assert_allclose(late["delta_e_applied"], 0.7 * late["delta_e_position"], rtol=1e-12)
    # settled at the manoeuvre's end: the applied elevator is that condition's trim elevator,
    # so the controller asks 1/0.7 of it of the damaged surface
    end = ghv.trim(ghv.cruise[0] + 1000.0, ghv.cruise[1] + 10000.0)
    assert float(late["delta_e_applied"].mean()) == pytest.approx(end.delta_e, rel=0.05)


def test_what_the_vehicle_lacks_is_one_line(ghv):
    with pytest.raises(ConfigError, match="no state 'eta1'"):
        hyperftc.simulate("cruise", "pid", ["bias:eta1:0.1@10"], vehicle=ghv, duration=20.0)
    with pytest.raises(ConfigError, match="unknown state 'eta2'"):
        hyperftc.simulate("cruise", "pid", vehicle=ghv, duration=20.0, noise={"eta2": 0.1})
    from hyperftc.controllers.replay import Replay

    n = 2000
    ctrl = Replay(np.zeros((n, 2)), np.zeros((n, 11)), np.zeros((2, 11)))
    with pytest.raises(ConfigError, match="needs a vehicle with elastic states") as info:
        hyperftc.simulate("cruise", ctrl, vehicle=ghv, duration=20.0)
    assert "\n" not in str(info.value)
    assert resolve_vehicle("winged-cone") is resolve_vehicle("winged_cone")


def test_sweep_and_margins_fly_it(ghv):
    from hyperftc.analysis.margins import Settings, margins
    from hyperftc.experiments.sweep import run_sweep

    sw = run_sweep("cruise", ["pid"], "0:0.6:0.3", duration=150.0, vehicle="winged-cone",
                   progress=False)
    assert sw["vehicle"] == "winged_cone"
    assert sw["controllers"]["pid"]["max_tolerated_loss"] == pytest.approx(0.6)  # ideal world
    assert sw["ceiling"] > 0.9  # the trim elevator is -0.4 deg of +/-20 deg
    m = margins("cruise", ["pid"], [0.0], settings=Settings(delay_tol=0.01, delay_max=0.3, gain_channels=(),
                                                       delay_channels=("both",), duration=150.0),
                vehicle="winged-cone", progress=False)
    assert m.vehicle["vehicle"] == "winged_cone"
    e = m.entry("pid", "cruise", 0.0)
    assert 0.0 < e["time_delay_margin_s"] < 0.3
    assert e.get("linear_time_delay_margin_s") is None  # no linear margins on this layout


def test_compare_cli_prints_its_table(capsys):
    from hyperftc.cli.main import main

    args = ["compare", "--vehicle", "winged-cone", "--controller", "pid", "--controller", "l1",
            "--mc-runs", "2", "--workers", "1"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "vehicle: winged_cone" in out and "15,060 ft/s, 110,000 ft" in out
    assert "16,060 ft/s, 120,000 ft" in out  # the vehicle's own manoeuvre
    table = [line.split() for line in out.splitlines() if line.startswith(("pid ", "l1 "))]
    assert [row[0] for row in table] == ["pid", "l1"] and all(row[1] == "0.60" for row in table)
    assert main(args + ["--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert "winged_cone" in json.dumps(doc.get("vehicle", doc))


@pytest.fixture
def flown(monkeypatch):
    """The (plant, model) of every run in this process."""
    import importlib

    sim = importlib.import_module("hyperftc.simulation.simulate")
    seen: list = []
    real = sim.run_arrays

    def run_arrays(*args, **kw):
        raw = real(*args, **kw)
        seen.append((raw.vehicle, raw.nominal, raw.trim.state.copy()))
        return raw

    monkeypatch.setattr(sim, "run_arrays", run_arrays)
    return seen


def test_tune_and_montecarlo_fly_it(ghv, flown, capsys, tmp_path):
    import tomllib

    from hyperftc.cli.main import main

    out = tmp_path / "pid-wc.toml"
    assert main(["tune", "pid", "--vehicle", "winged-cone", "--budget", "5", "--popsize", "1",
                 "--scenario", "cruise", "--duration", "60", "--workers", "1", "--out", str(out)]) == 0
    assert tomllib.loads(out.read_text())["tuning"]["vehicle"] == "winged_cone"
    assert main(["montecarlo", "--vehicle", "winged-cone", "--runs", "2", "--duration", "40",
                 "--controllers", "pid", "--uncertainty", "CD_0=uniform:-0.05:0.05", "--workers", "1",
                 "--no-report", "--quiet", "--out", str(tmp_path / "mc"), "--json"]) == 0
    manifest = json.loads((tmp_path / "mc" / "manifest.json").read_text())
    assert manifest["config"]["vehicle"] == {"name": "winged_cone"}
    assert flown
    trim = ghv.flight_trim(*ghv.cruise).state
    for plant, model, x0 in flown:  # every run flew the winged cone (the MC's plants drawn around it)
        assert isinstance(plant, WingedCone) and model.params == ghv.params
        assert plant.params.replace(CD_0=ghv.params.CD_0) == ghv.params
        assert x0.shape == (7,)
        if plant == ghv:
            np.testing.assert_allclose(x0, trim, rtol=1e-12)


def test_trim_cli_at_its_reference_condition(ghv, capsys):
    from hyperftc.cli.main import main

    assert main(["trim", "--vehicle", "winged-cone", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    tp = ghv.trim()
    assert (r["velocity"], r["altitude"]) == ghv.cruise
    assert r["alpha_deg"] == pytest.approx(math.degrees(tp.alpha), rel=1e-12)
    assert r["unstable_poles"] == 1  # the short period (C_M,alpha > 0 at trim)
    assert main(["trim", "--vehicle", "winged-cone", "--velocity", "8000"]) == 2
    assert "outside the model's range" in capsys.readouterr().err


def test_a_study_of_another_vehicle_names_it():
    from hyperftc.experiments.study_report import vehicle_text

    assert vehicle_text({"claims": []}) == ""
    assert vehicle_text({"vehicle": "paper", "vehicle_overrides": {}, "nominal_overrides": {}}) == ""
    t = vehicle_text({"vehicle": "winged_cone", "vehicle_overrides": {}, "nominal_overrides": {}})
    assert t.startswith("Vehicle flown: winged_cone, not the paper's")
    t = vehicle_text({"vehicle": "paper", "vehicle_overrides": {"CD_0": 0.01}, "nominal_overrides": {}})
    assert "paper with CD_0 = 0.01" in t


def test_analyses_on_the_flexible_layout_say_so(ghv, capsys):
    from hyperftc.analysis.closedloop import closed_loop_poles
    from hyperftc.cli.main import main

    with pytest.raises(ConfigError, match="eleven-state layout; the winged_cone vehicle has its own"):
        closed_loop_poles("pid", *ghv.cruise, vehicle=ghv)
    assert main(["ceiling", "--dynamic", "--vehicle", "winged-cone"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("hyperftc: error: the dynamic ceiling") and "internal" not in err[-1]
    assert main(["ceiling", "--vehicle", "winged-cone", "--json"]) == 0  # the static one flies it
    r = json.loads(capsys.readouterr().out)
    assert r["static_ceiling"] == pytest.approx(1 - abs(ghv.trim().delta_e) / math.radians(20.0), abs=1e-6)
