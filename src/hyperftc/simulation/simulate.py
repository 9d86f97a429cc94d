"""``hyperftc.simulate``: one closed-loop run as an :class:`xarray.Dataset`."""

from __future__ import annotations

import dataclasses
import json
import math
import time
from typing import Any, Mapping

import numpy as np

from hyperftc.errors import ConfigError
from hyperftc.faults.models import Fault, pack_faults, parse_faults
from hyperftc.scenarios.references import REF_NAMES, Scenario, get_scenario
from hyperftc.simulation import loop
from hyperftc.simulation.streaming import new_accumulator
from hyperftc.vehicle.dynamics import DENSITY_STEP_MAX
from hyperftc.vehicle.model import Vehicle, describe, packaged_table, parameter_table
from hyperftc.vehicle.parameters import STATE_NAMES, X


@dataclasses.dataclass(frozen=True)
class SimOptions:
    """Integration and divergence settings (defaults documented in docs/simulation.md).

    The four actuator fields are kept for compatibility only: a nonzero one sets the
    same-named setting of the run's :class:`~hyperftc.conditions.Conditions` (``actuators``
    section), where actuators are modelled (docs/conditions.md).
    """

    n_sub: int = 1  # RK4 plant sub-steps per controller sample (docs/simulation.md)
    phi_rate_limit: float = 0.0  # -> Conditions actuators.phi_rate_limit (1/s)
    elevator_rate_limit_dps: float = 0.0  # -> actuators.elevator_rate_limit_dps (deg/s)
    phi_time_constant: float = 0.0  # -> actuators.phi_time_constant (s)
    elevator_time_constant: float = 0.0  # -> actuators.elevator_time_constant (s)
    alpha_max_deg: float = 20.0  # divergence: |alpha| beyond this
    h_error_max: float = 5000.0  # divergence: |h - h_ref| beyond this (ft)
    V_error_max: float = 2000.0  # divergence: |V - V_ref| beyond this (ft/s)

    def __post_init__(self):
        if isinstance(self.n_sub, bool) or not isinstance(self.n_sub, (int, np.integer)) \
                or not 1 <= self.n_sub <= 1000:
            raise ConfigError(f"n_sub must be an integer in [1, 1000], got {self.n_sub!r}")
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(v) or v < 0:
                raise ConfigError(f"simulation option {f.name} must be a finite, non-negative number")
        if self.alpha_max_deg > 45.0:
            raise ConfigError(f"alpha_max_deg must be at most 45 (the model's angle domain), "
                              f"got {self.alpha_max_deg:g}")

    def bounds(self, params=None) -> np.ndarray:
        """The loop's divergence bounds (:data:`~hyperftc.simulation.loop.B_ALPHA`...): these
        options' and the velocity and altitude range of the vehicle's ``params`` (default
        the paper's): half the lowest to 1.5 times the highest modelled speed, 20,000 ft
        beyond the altitude range."""
        if params is None:
            from hyperftc.vehicle.parameters import VehicleParameters

            params = VehicleParameters.paper()
        return np.array([math.radians(self.alpha_max_deg), self.h_error_max, self.V_error_max,
                         *loop.range_bounds(params)])

    def apply_to(self, conditions):
        """``conditions`` with this object's nonzero actuator fields set (the one home of
        actuator settings is :class:`~hyperftc.conditions.Conditions`)."""
        changes = {f"actuators.{name}": getattr(self, name) for name in _ACTUATOR_FIELDS
                   if getattr(self, name) != 0.0}
        return conditions.replace(**changes) if changes else conditions


_ACTUATOR_FIELDS = ("phi_rate_limit", "elevator_rate_limit_dps", "phi_time_constant",
                    "elevator_time_constant")


def get_controller(spec: Any, scenario: str = "cruise"):
    """A controller from a registered name (``pid``, ``l1``, ``open-loop``...), a mapping
    ``{"name": ..., parameters}`` or an instance (see :mod:`hyperftc.controllers.registry`)."""
    from hyperftc.controllers.registry import make_controller

    return make_controller(spec, scenario)


def check_time(duration, dt=0.01) -> int:
    """Validate a run's ``duration`` and sample time ``dt``; returns the number of samples."""
    for name, v in (("duration", duration), ("dt", dt)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
                or not math.isfinite(v) or v <= 0:
            raise ConfigError(f"{name} must be a positive number of seconds, got {v!r}")
    n = duration / dt
    if not math.isfinite(n) or n > 5_000_000:
        raise ConfigError(f"duration / dt = {n:.3g} samples is too many (at most 5,000,000)")
    if abs(n - round(n)) > 1e-6 * max(1.0, n):
        raise ConfigError(f"duration {duration:g} s is not a whole number of samples of dt {dt:g} s")
    if round(n) < 1:
        raise ConfigError(f"duration {duration:g} s is shorter than one sample (dt {dt:g} s)")
    return int(round(n))


def check_settling_time(settling_time, duration) -> float:
    """A metrics start time must lie in [0, duration)."""
    if isinstance(settling_time, bool) or not isinstance(settling_time, (int, float, np.floating,
                                                                         np.integer)) \
            or not math.isfinite(settling_time) or not 0 <= settling_time < duration:
        raise ConfigError(f"settling time must be in [0, {duration:g}) s (the run), "
                          f"got {settling_time!r}")
    return float(settling_time)


def check_seed(seed) -> None:
    """A noise seed is None or a non-negative integer."""
    if seed is None:
        return
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")


def max_plant_step(params) -> tuple[float, str]:
    """The longest RK4 step ``dt / n_sub`` the simulator accepts for these parameters, and why.

    * RK4's stability interval on the imaginary axis is |h omega| < 2.83: a longer step
      makes the fastest elastic mode (omega_3 = 109 rad/s in the paper) grow without
      bound, so h <= 2.8 / max(omega_i) (0.0257 s);
    * the RK4 stages take their density from the step's start by a series that is exact
      for |dh| / hs <= ``DENSITY_STEP_MAX`` (:func:`~hyperftc.vehicle.dynamics.density_step`);
      with |h_dot| <= 1.5 V_max that is h <= 0.05 hs / (1.5 V_max) (0.0475 s).
    """
    own = getattr(params, "plant_step_limit", None)
    if own is not None:  # a vehicle of another form says its own (the winged cone)
        return own()
    elastic = 2.8 / max(params.omega1, params.omega2, params.omega3)
    density = DENSITY_STEP_MAX * params.hs / (1.5 * params.V_max)
    if elastic <= density:
        return elastic, "RK4 is unstable on the fastest elastic mode beyond it"
    return density, "the stage-density series is exact only up to it"


@dataclasses.dataclass
class RawRun:
    """Arrays of one run (rows 0 .. n_rows-1 valid), before packaging as a Dataset."""

    t: np.ndarray
    xs: np.ndarray
    us: np.ndarray
    fs: np.ndarray
    logs: np.ndarray
    refs: np.ndarray
    status_code: int
    limits: tuple
    trim: Any
    # what the run was made of (resolved inputs), for packaging and provenance
    controller: Any = None
    faults: tuple = ()
    scenario: Any = None
    options: Any = None
    duration: float = 0.0
    dt: float = 0.01
    vehicle: Any = None
    nominal: Any = None
    conditions: Any = None
    acc: Any = None  # the metrics accumulated by the loop (simulation/streaming.py)
    de_col: Any = None  # the elevator positions, for a run that kept no history
    history: bool = True  # False: t, xs, us, fs, logs and refs are empty
    loop_seconds: float = 0.0  # wall time of the compiled loop alone (benchmarks/bench_campaign.py)
    elements: Any = None  # replaced loop elements: name -> kernel's module.qualname

    def metrics(self, hf_cutoff: float = 15.0, hf: bool = True) -> dict:
        """The run's metrics as the loop accumulated them (judged from the ``settling_time``
        given to :func:`run_arrays`); equal to the bit to :func:`~hyperftc.simulation.metrics.
        compute_metrics` on the history.  ``hf=False`` skips the elevator's FFT (its two
        high-frequency metrics are NaN)."""
        from hyperftc.simulation.metrics import elevator_hf
        from hyperftc.simulation.streaming import finalize

        if not hf:
            return finalize(self.acc, self.status, self.dt, (math.nan, math.nan))
        de = self.us[:, loop.C_DE_POS] if self.history else self.de_col
        # contiguous first: the finiteness checks and the spectrum then read 0.4 MB, not a
        # strided column of the whole output block
        de = np.ascontiguousarray(de, dtype=float)
        return finalize(self.acc, self.status, self.dt, elevator_hf(de, self.dt, hf_cutoff))

    @property
    def status(self) -> str:
        return loop.STATUS[self.status_code][0]

    @property
    def reason(self) -> str:
        return loop.STATUS[self.status_code][1]


def _checked(scenario, controller, faults, duration, dt, vehicle, options, seed, conditions):
    """Every input of a run checked, as :func:`run_arrays` uses them (nothing flown)."""
    from hyperftc.conditions import as_conditions

    vehicle = Vehicle() if vehicle is None else vehicle
    scen = get_scenario(scenario, vehicle)
    options = SimOptions() if options is None else options
    cond = options.apply_to(as_conditions(conditions))
    duration = scen.default_duration if duration is None else duration
    n = check_time(duration, dt)
    check_seed(seed)
    limit, why = max_plant_step(vehicle.params)
    if dt / options.n_sub > limit:
        raise ConfigError(f"plant step dt/n_sub = {dt / options.n_sub:g} s exceeds {limit:.4g} s "
                          f"({why}); raise n_sub or lower dt")
    ctrl = get_controller(controller, scen.name)
    _check_flies(ctrl, vehicle, controller)
    faults = parse_faults(faults)
    names = vehicle.flight_names
    for f in faults:
        if f.is_sensor and f.channel not in names:
            raise ConfigError(f"fault {f.spec()}: the {_vehicle_name(vehicle)} vehicle has no state "
                              f"{f.channel!r} (its states: {', '.join(names)})")
    fault_arr = pack_faults(faults, duration, vehicle.params)
    cond.delay_steps(dt / options.n_sub)
    cond.actuators.limits(vehicle.params)
    return vehicle, scen, options, cond, duration, n, ctrl, faults, fault_arr


def _vehicle_name(vehicle) -> str:
    return describe(vehicle.params)[0]


def _check_flies(ctrl, vehicle, spec) -> None:
    """A controller that needs what the vehicle lacks (``requires``: e.g. ``"elastic"``)
    says so in one line; so does a vehicle whose flight layout does not start with the
    flight header every controller reads (V, h, gamma, theta, Q)."""
    names = tuple(vehicle.flight_names)
    if names[:len(FLIGHT_HEADER)] != FLIGHT_HEADER:
        raise ConfigError(f"the {_vehicle_name(vehicle)} vehicle's flight layout must start with "
                          f"{', '.join(FLIGHT_HEADER)} (it is {', '.join(names)})")
    for feature in getattr(ctrl, "requires", ()):
        if not getattr(vehicle, feature, False):
            raise ConfigError(f"controller {_label(spec, ctrl)!r} needs a vehicle with {feature} states; "
                              f"the {_vehicle_name(vehicle)} vehicle has none")


#: The states every vehicle's flight layout starts with, in this order: what the sensors
#: measure and every controller reads (the flexible vehicle's first five).
FLIGHT_HEADER = ("V", "h", "gamma", "theta", "Q")


def check_run(scenario="cruise", controller: Any = "pid", faults=(), duration=None, dt=0.01, *,
              vehicle=None, nominal=None, options: SimOptions | None = None, noise=None,
              seed=None, conditions=None, settling_time: float = 0.0) -> None:
    """Check every input of a run as :func:`simulate` would (scenario, controller, faults
    against the duration, time step, conditions and their delays, noise, settling time)
    without flying it: a multi-run command calls it on each distinct case before its
    first run, so that no error can come from a worker."""
    vehicle, scen, options, cond, duration, n, ctrl, faults, fault_arr = _checked(
        scenario, controller, faults, duration, dt, vehicle, options, seed, conditions)
    check_settling_time(settling_time, duration)
    if noise:
        if not isinstance(noise, Mapping):
            raise ConfigError("noise must be a mapping STATE -> sigma")
        for k, v in noise.items():
            if k not in vehicle.flight_names:
                raise ConfigError(f"noise: unknown state {k!r}")
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(v) or v < 0:
                raise ConfigError(f"noise {k}: sigma must be a finite number >= 0, got {v!r}")


def run_arrays(scenario, controller, faults=(), duration=None, dt=0.01, *, vehicle=None, nominal=None,
               options: SimOptions | None = None, noise: Mapping[str, float] | None = None,
               seed: int | None = None, compiled: bool = True, conditions=None,
               history: bool = True, settling_time: float = 0.0,
               elements: Mapping | None = None) -> RawRun:
    """Run the compiled loop and return the raw arrays and the resolved inputs (the core of
    :func:`simulate`; batches use it directly to skip the Dataset).

    The loop accumulates the run's metrics, judged from ``settling_time``, as it goes
    (:meth:`RawRun.metrics`).  ``history=False`` keeps no history (a campaign's runs): the
    loop writes one row over and over and keeps only the elevator column, and the arrays
    of the result are empty.

    ``conditions`` (:func:`~hyperftc.conditions.as_conditions`: None = ``ideal``, a preset
    name, a TOML file, a dict or a Conditions) sets the actuators, delays, sensors and the
    controller model's errors; ``noise`` adds to (and overrides per state) its sensor noise,
    and ``seed`` (default: the conditions' ``sensors.seed``) seeds every random draw.
    ``elements`` replaces element kernels of the loop (``{"sense": kernel}``; the plant, the
    sensors, the actuators: :data:`~hyperftc.simulation.loop.ELEMENTS`) by kernels of the
    same signature (a new flight-condition element, without an edit of the loop).
    """
    from hyperftc.faults.sensors import sensor_noise_draws

    vehicle, scen, options, cond, duration, n, ctrl, faults, fault_arr = _checked(
        scenario, controller, faults, duration, dt, vehicle, options, seed, conditions)
    nominal = cond.controller_model(vehicle if nominal is None else nominal)
    t = np.arange(n + 1 if history else 0) * dt  # the loop needs no time grid
    refs = scen.table(n, dt)
    V0, h0, g0 = scen.initial()
    trim = vehicle.flight_trim(V0, h0, g0)
    x0 = trim.state.copy()
    names = vehicle.flight_names
    u0 = trim.control.copy()
    cp, cs = ctrl.build(nominal, x0, u0, dt, faults)
    pn = nominal.packed
    h = dt / options.n_sub
    act = cond.actuator_table(vehicle.params, h)
    delay = cond.delay_steps(h)
    sensors = cond.sensor_table(dt, x0, names)
    sigmas = {**cond.noise_sigmas(), **(dict(noise) if noise else {})}
    rng = np.random.default_rng(cond.sensors.seed if seed is None else seed)
    noise_arr = _noise(sigmas, n + 1, rng, names)
    draws = sensor_noise_draws(fault_arr, n + 1, rng)
    phi_lim, de_lim = cond.actuators.limits(nominal.params)
    limits = (*phi_lim, *de_lim)
    acc = new_accumulator(float(settling_time), limits,
                          rate_limit_dps=cond.elevator_rate_limit_dps, dt=float(dt))
    # every row up to n_rows is written by the loop
    out = loop.new_output(n + 1 if history else 1, len(names))
    kernels = {"plant": vehicle.plant, **(elements or {})} if vehicle.plant is not None else elements
    de_col = np.empty(0 if history else n + 1)
    t_loop = time.perf_counter()
    status, rows = loop.run_closed_loop(type(ctrl).step, x0, u0, vehicle.packed, pn, cp, cs, refs,
                                        fault_arr, act, noise=noise_arr, dt=float(dt),
                                        n_sub=int(options.n_sub), bounds=options.bounds(vehicle.params),
                                        out=out,
                                        compiled=compiled, delay=delay, sensors=sensors,
                                        sensor_draws=draws, acc=acc, de_col=de_col,
                                        label=_label(controller, ctrl), elements=kernels)
    t_loop = time.perf_counter() - t_loop
    rows = int(rows)
    keep = rows if history else 0
    xs, us, fs, logs = loop.split_output(out, len(names))
    return RawRun(t=t[:keep], xs=xs[:keep], us=us[:keep], fs=fs[:keep], logs=logs[:keep],
                  refs=refs[:keep], status_code=int(status), limits=limits, trim=trim,
                  controller=ctrl, faults=faults, scenario=scen, options=options,
                  duration=duration, dt=dt, vehicle=vehicle, nominal=nominal, conditions=cond,
                  acc=acc, de_col=de_col[:rows], history=history, loop_seconds=t_loop,
                  elements=_element_names(elements))


def _element_names(elements) -> dict:
    """The replaced loop elements by the kernels' names (``module.qualname``), for a run's
    configuration."""
    out = {}
    for k, fn in (elements or {}).items():
        py = getattr(fn, "py_func", fn)
        out[k] = f"{getattr(py, '__module__', '?')}.{getattr(py, '__qualname__', repr(fn))}"
    return out


def _label(spec, ctrl) -> str:
    """The controller a user asked for, by the name they used (for messages)."""
    if isinstance(spec, str):
        return spec
    if isinstance(spec, Mapping) and isinstance(spec.get("name"), str):
        return spec["name"]
    return str(getattr(ctrl, "name", type(ctrl).__name__))


def _noise(noise, rows, rng, names=STATE_NAMES):
    """White measurement noise, (rows, number of ``names``: the flight states), drawn from
    ``rng`` state by state in the order of ``noise`` (empty when there is none)."""
    if not noise:
        return np.zeros((0, len(names)))
    arr = np.zeros((rows, len(names)))
    for name, sigma in noise.items():
        if name not in names:
            raise ConfigError(f"noise on unknown state {name!r}; states are {', '.join(names)}")
        if isinstance(sigma, bool) or not isinstance(sigma, (int, float, np.floating, np.integer)) \
                or not (math.isfinite(sigma) and sigma >= 0) or math.copysign(1.0, sigma) < 0:
            raise ConfigError(f"noise standard deviation for {name} must be a number >= 0 "
                              f"(not negative, not -0), got {sigma!r}")
        arr[:, names.index(name)] = rng.normal(0.0, sigma, rows)
    return arr


def simulate(scenario: str | Scenario = "cruise", controller: Any = "pid", faults=(),
             duration: float | None = None, dt: float = 0.01, *, vehicle: Vehicle | None = None,
             nominal: Vehicle | None = None, options: SimOptions | None = None,
             noise: Mapping[str, float] | None = None, seed: int | None = None,
             compiled: bool = True, settling_time: float = 0.0, conditions=None,
             elements: Mapping | None = None):
    """Simulate one closed-loop run and return an :class:`xarray.Dataset`.

    ``vehicle`` is the simulated plant, ``nominal`` the controller's model of it
    (default: the same; the conditions' ``model_errors`` apply on top).  ``conditions``
    are the flight conditions (None = the ``ideal`` preset, today's behaviour; see
    :func:`run_arrays` and docs/conditions.md).  ``faults`` are :class:`~hyperftc.faults.Fault`
    objects or CLI strings such as ``"loss:elevator:0.3@50"``.  ``duration=None`` flies the
    scenario's own duration (500 s for ``cruise`` and ``maneuver``).  A diverging run
    stops early; its ``status`` attribute is ``"diverged"`` with ``reason`` and ``t_end``.
    ``elements`` replaces element kernels of the loop (:func:`run_arrays`; the run's
    configuration names them).  ``ds.hyperftc`` gives its metrics, configuration, figures and saving
    (:mod:`hyperftc.reports.accessor`).
    """
    if settling_time:
        d = get_scenario(scenario).default_duration if duration is None else duration
        check_time(d, dt)
        check_settling_time(settling_time, d)
    raw = run_arrays(scenario, controller, faults, duration, dt, vehicle=vehicle, nominal=nominal,
                     options=options, noise=noise, seed=seed, compiled=compiled,
                     conditions=conditions, settling_time=settling_time, elements=elements)
    return to_dataset(raw, noise, seed, settling_time, nominal_given=nominal is not None)


def to_dataset(raw: RawRun, noise=None, seed=None, settling_time=None, nominal_given=True):
    """Package a :class:`RawRun` as the result Dataset (variables, units, metrics, config).

    The metrics are the loop's own (:meth:`RawRun.metrics`: its accumulator, judged from
    the settling time :func:`run_arrays` was given, and the elevator's high-frequency
    content); ``settling_time`` is accepted for compatibility and must be that time.  The
    attributes ``config`` and ``metrics`` are plain dicts (JSON-able values); :func:`save`
    writes them as JSON and :func:`load` reads them back as dicts (docs/simulation.md).
    """
    from hyperftc._version import __version__
    from hyperftc.simulation.streaming import M

    if settling_time is not None and float(settling_time) != float(raw.acc[M.t_settle]):
        raise ValueError(f"to_dataset: settling time {settling_time!r} is not the run's "
                         f"({float(raw.acc[M.t_settle])!r}, given to run_arrays)")
    t = raw.t
    data = {}
    for i, name in enumerate(raw.vehicle.flight_names):
        data[name] = raw.xs[:, i]
    data["alpha"] = raw.xs[:, X.theta] - raw.xs[:, X.gamma]
    refs = raw.refs.copy()  # the scenario's table is shared, read-only: one copy, its columns
    for i, name in enumerate(REF_NAMES):
        data[name] = refs[:, i]
    data["V_error"] = raw.xs[:, X.V] - refs[:, 0]
    data["h_error"] = raw.xs[:, X.h] - refs[:, 2]
    for i, name in enumerate(("phi_cmd", "phi_position", "phi_applied",
                              "delta_e_cmd", "delta_e_position", "delta_e_applied")):
        data[name] = raw.us[:, i]
    data["phi_effectiveness"] = raw.fs[:, 0]
    data["elevator_effectiveness"] = raw.fs[:, 1]
    layout, declared = raw.controller.log_layout, (raw.controller.log_units, type(raw.controller).log_units)
    units = {}
    for name in raw.controller.log_names:  # the controller's own declared log
        data[f"ctrl_{name}"] = raw.logs[:, layout[name]]
        u = declared[0].get(name) or declared[1].get(name) or LOG_ATTRS.get(name, (None, name))
        units[f"ctrl_{name}"] = (u, LOG_ATTRS.get(name, (None, name))[1]) if isinstance(u, str) else tuple(u)
    vname, vover = describe(raw.vehicle.params)
    config = {
        "scenario": raw.scenario.name,
        "controller": raw.controller.config(),
        "faults": [f.spec() for f in raw.faults],
        "duration": raw.duration,
        "dt": raw.dt,
        "options": dataclasses.asdict(raw.options),
        "vehicle": vname,
        "vehicle_overrides": vover,
        "nominal_overrides": _diff(raw.nominal, vname) if nominal_given else None,
        "noise": dict(noise) if noise else None,
        "seed": seed,
        "conditions": raw.conditions.as_dict(),
        **({"elements": dict(raw.elements)} if raw.elements else {}),
    }
    attrs = {
        "status": raw.status,
        "reason": raw.reason,
        "t_end": float(t[-1]) if t.size else 0.0,
        "hyperftc_version": __version__,
        "config": _plain(config),
        "metrics": _plain(raw.metrics()),
        "phi_min": raw.limits[0], "phi_max": raw.limits[1],
        "delta_e_min": raw.limits[2], "delta_e_max": raw.limits[3],
        "trim_alpha": raw.trim.alpha, "trim_phi": raw.trim.phi, "trim_delta_e": raw.trim.delta_e,
    }
    return _dataset(t, data, units, attrs)


def _dataset(t, data: dict, units: dict, attrs: dict):
    """The Dataset of the 1-D variables ``data`` (name -> array over ``t``) with their
    ``(units, long_name)`` (:data:`VARIABLE_ATTRS`, else ``units``) and ``attrs``.

    Built directly (``xarray.Dataset._construct_direct``, what xarray's own operations
    use): the public constructor aligns and copies ~40 variables one by one, about 1 ms
    per run, as much as 10 % of a 500 s run.  Where that private constructor is missing
    or changed, the public one (same Dataset; ``tests/test_result_api.py`` compares both).
    """
    import xarray as xr

    def var_attrs(name):
        u = VARIABLE_ATTRS.get(name) or units.get(name)
        return {"units": u[0], "long_name": u[1]} if u else None

    try:
        import pandas as pd
        from xarray.core.indexes import PandasIndex

        index = PandasIndex(pd.Index(t, name="time"), "time")
        time_var = index.create_variables(
            {"time": xr.Variable(("time",), t, var_attrs("time"))})["time"]
        variables = {"time": time_var}
        for name, values in data.items():
            variables[name] = xr.Variable(("time",), values, var_attrs(name), fastpath=True)
        return xr.Dataset._construct_direct(variables, {"time"}, {"time": t.shape[0]}, attrs,
                                            {"time": index})
    except (AttributeError, TypeError, ImportError):  # pragma: no cover - another xarray
        return _dataset_public(t, data, units, attrs)


def _dataset_public(t, data: dict, units: dict, attrs: dict):
    """:func:`_dataset` through xarray's public constructor."""
    import xarray as xr

    def var_attrs(name):
        u = VARIABLE_ATTRS.get(name) or units.get(name)
        return {"units": u[0], "long_name": u[1]} if u else None

    variables = {name: xr.Variable(("time",), values, var_attrs(name))
                 for name, values in data.items()}
    return xr.Dataset(variables, coords={"time": xr.Variable(("time",), t, var_attrs("time"))},
                      attrs=attrs)


#: ``(units, long_name)`` of the result variables (UDUNITS spelling; "1" = dimensionless).
#: The elastic deflections eta_i are the generalised coordinates of eq. (5) for mass-
#: normalised mode shapes, whose units are ft slug^(1/2) (Bolender & Doman, 2007).
VARIABLE_ATTRS = {
    "time": ("s", "time"),
    "V": ("ft/s", "velocity"), "h": ("ft", "altitude"),
    "gamma": ("rad", "flight-path angle"), "theta": ("rad", "pitch angle"),
    "Q": ("rad/s", "pitch rate"), "alpha": ("rad", "angle of attack"),
    "beta": ("1", "engine throttle state (winged cone)"),
    "beta_dot": ("1/s", "engine throttle state rate (winged cone)"),
    **{f"eta{i}": ("ft slug^0.5", f"elastic mode {i} generalised coordinate") for i in (1, 2, 3)},
    **{f"eta{i}_dot": ("ft slug^0.5/s", f"elastic mode {i} generalised coordinate rate")
       for i in (1, 2, 3)},
    "V_ref": ("ft/s", "velocity reference"), "V_ref_dot": ("ft/s^2", "velocity reference rate"),
    "h_ref": ("ft", "altitude reference"), "h_ref_dot": ("ft/s", "altitude reference rate"),
    "h_ref_ddot": ("ft/s^2", "altitude reference acceleration"),
    "V_error": ("ft/s", "velocity tracking error V - V_ref"),
    "h_error": ("ft", "altitude tracking error h - h_ref"),
    "phi_cmd": ("1", "fuel equivalence ratio, commanded"),
    "phi_position": ("1", "fuel equivalence ratio, actuator position"),
    "phi_applied": ("1", "fuel equivalence ratio, applied (after faults)"),
    "delta_e_cmd": ("rad", "elevator deflection, commanded"),
    "delta_e_position": ("rad", "elevator deflection, actuator position"),
    "delta_e_applied": ("rad", "elevator deflection, applied (after faults)"),
    "phi_effectiveness": ("1", "fuel equivalence ratio effectiveness (1 = healthy)"),
    "elevator_effectiveness": ("1", "elevator effectiveness (1 = healthy)"),
}

#: ``(units, long_name)`` of the signals ``ctrl_<name>`` (units: the controllers declare them).
LOG_ATTRS = {
    "gamma_cmd": ("rad", "flight-path angle command"),
    "theta_cmd": ("rad", "pitch angle command"),
    "Q_cmd": ("rad/s", "pitch rate command"),
    "a_V": ("ft/s^2", "velocity loop demanded acceleration"),
    "a_Q": ("rad/s^2", "pitch loop demanded pitch acceleration"),
    "sigma_V": ("1", "L1 effectiveness error estimate, velocity loop"),
    "omega_V": ("ft/s^2", "L1 lumped uncertainty estimate, velocity loop"),
    "sigma_Q": ("1", "L1 effectiveness error estimate, pitch loop"),
    "omega_Q": ("rad/s^2", "L1 lumped uncertainty estimate, pitch loop"),
    "x_tilde_Q": ("rad/s", "L1 pitch-rate prediction error"),
}


def _diff(vehicle: Vehicle | None, base: str = "paper") -> dict:
    """The parameters and model options in which ``vehicle`` differs from the packaged
    vehicle ``base``."""
    if vehicle is None:
        return {}
    ref = packaged_table(base)
    return {k: v for k, v in parameter_table(vehicle.params).items() if ref[k] != v}


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, tuple):
        return list(o)
    if isinstance(o, Fault):
        return o.spec()
    return str(o)


def _plain(o):
    """``o`` as the plain values JSON would give back (what :func:`save` writes): dicts
    with string keys, lists for tuples and arrays, Python numbers, fault specs.  Every NaN
    is the one object ``math.nan``, as :func:`load` reads it: a dict holding a NaN then
    equals itself after a round trip (dict equality compares identical objects as equal)."""
    if isinstance(o, dict):
        return {str(k): _plain(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_plain(v) for v in o]
    if isinstance(o, float):
        return math.nan if o != o else float(o)
    if o is None or isinstance(o, (str, bool, int)):
        return o.item() if isinstance(o, np.generic) else o
    return _plain(_json_default(o))


def _parse_constant(name: str) -> float:
    """JSON's NaN and infinities; NaN as the one object ``math.nan`` (see :func:`_plain`)."""
    return {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}[name]


#: The Dataset attributes that hold a dict in memory and JSON in a file.
JSON_ATTRS = ("config", "metrics")


def run_attr(ds, key: str) -> dict:
    """The dict attribute ``key`` (``"config"`` or ``"metrics"``) of a result Dataset: the
    dict itself (a copy) in memory, parsed when it is JSON text (a file another tool read)."""
    import copy

    raw = ds.attrs[key]
    if isinstance(raw, (str, bytes)):
        return json.loads(raw, parse_constant=_parse_constant)
    return copy.deepcopy(dict(raw))


def run_metrics(ds) -> dict:
    """The metrics stored with a result Dataset (a dict; docs/simulation.md)."""
    return run_attr(ds, "metrics")


def run_config(ds) -> dict:
    """What a result Dataset's run was made of (``attrs['config']``, a dict)."""
    return run_attr(ds, "config")


def save(ds, path) -> None:
    """Write a result Dataset to netCDF atomically: encoded in memory, then written whole
    to a temporary file beside ``path`` and renamed (HDF5 writing straight to a full disk
    can crash the process; this way a full disk is a one-line ConfigError and no torn file)."""
    from hyperftc.fileio import atomic_write_bytes, check_target

    check_target(path, "file")
    encoded = {k: json.dumps(v, default=_json_default) for k, v in ds.attrs.items()
               if k in JSON_ATTRS and not isinstance(v, (str, bytes))}
    if encoded:  # the dicts of the attributes as JSON text (netCDF attributes are flat)
        ds = ds.copy(deep=False)
        ds.attrs = {**ds.attrs, **encoded}
    try:
        data = ds.to_netcdf(engine="h5netcdf")
        atomic_write_bytes(path, bytes(data))
    except (TypeError, ValueError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"cannot write {path}: the Dataset holds data netCDF cannot store "
                          f"({exc})") from None


def load(path):
    """Read a result Dataset written by :func:`save` (through
    :func:`hyperftc.fileio.read_bytes`: a missing, unreadable or damaged file is one line)."""
    import io
    from pathlib import Path

    import xarray as xr

    from hyperftc.errors import DataError
    from hyperftc.fileio import one_line, read_bytes

    path = Path(path)
    if not path.exists():
        raise ConfigError(f"result file not found: {path}")
    data = read_bytes(path, "result file", DataError, limit=None)
    try:
        ds = xr.load_dataset(io.BytesIO(data), engine="h5netcdf")
    except Exception as exc:  # h5py and xarray raise many types on a damaged file
        raise DataError(f"cannot read {path} as a hyperftc result: "
                        f"{exc.__class__.__name__}: {one_line(exc, 200)}") from None
    for k in JSON_ATTRS:  # back to the dicts a simulated Dataset holds
        raw = ds.attrs.get(k)
        if isinstance(raw, (str, bytes)):
            try:
                value = json.loads(raw, parse_constant=_parse_constant)
            except ValueError:
                continue  # not JSON: left as it is (ds.hyperftc says so when it is read)
            if isinstance(value, dict):
                ds.attrs[k] = value
    return ds
