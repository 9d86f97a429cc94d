"""The compiled closed loop: controller sampled every dt, output held, RK4 plant sub-steps.

One loop, :func:`run_closed_loop`, runs a whole simulation.  It is written once
(:func:`_run_samples`) and compiled per controller (:func:`sample_loop`), with that
controller's ``step`` kernel inlined where the loop samples it: at each sample
``t_k = k dt`` it measures the state (:func:`~hyperftc.faults.sensors.sense`: sensor
lag, noise, bias, sensor faults), samples the controller, logs everything and
integrates the plant over ``dt`` in ``n_sub`` RK4 steps; before each plant step the
held command passes the transport delay (:func:`~hyperftc.faults.actuators.delay_line`)
and the actuators with their faults (:func:`~hyperftc.faults.actuators.actuate`), whose
output is held over the step.  The controls logged at ``t_k`` are those of the first
plant step of the sample.  It stops early, keeping the data, when the state
diverges (see :data:`STATUS`).
"""

from __future__ import annotations

import math
from typing import Any, Mapping, NamedTuple

import numpy as np

from hyperftc.controllers.layout import N_LOG
from hyperftc.faults.actuators import actuate, actuator_state, delay_line
from hyperftc.faults.sensors import sense, sensor_mode, sensor_table  # noqa: F401 - bound by default
from hyperftc.numerics import compile_notice, kernel, pure_python, specialise
from hyperftc.scenarios.references import R
from hyperftc.simulation.streaming import accumulate, new_accumulator
from hyperftc.trig import ANGLE_LIMIT
from hyperftc.vehicle.dynamics import rk4_step
from hyperftc.vehicle.parameters import N_STATES, X

#: Status codes returned by the loop.
STATUS = {
    0: ("ok", "completed"),
    1: ("diverged", "non-finite state"),
    2: ("diverged", "angle of attack beyond the bound"),
    3: ("diverged", "altitude error beyond the bound"),
    4: ("diverged", "velocity error beyond the bound"),
    5: ("diverged", "velocity outside the model's range"),
    6: ("diverged", "altitude outside the model's range"),
    7: ("diverged", "non-finite control command"),
    8: ("diverged", "flight-path angle outside the model's domain (45 deg)"),
}

# divergence bounds layout: alpha, tracking errors, the vehicle's velocity and altitude range
B_ALPHA, B_H_ERR, B_V_ERR, B_V_LO, B_V_HI, B_H_LO, B_H_HI = range(7)

def range_bounds(params) -> tuple[float, float, float, float]:
    """The divergence bounds :data:`B_V_LO`..:data:`B_H_HI` of a vehicle's parameters: half
    its lowest to 1.5 times its highest modelled speed, 20,000 ft beyond its altitude range."""
    return 0.5 * params.V_min, 1.5 * params.V_max, params.h_min - 20000.0, params.h_max + 20000.0


def free_bounds(params) -> np.ndarray:
    """Bounds that stop a run only outside the model's range (linearisations, analyses)."""
    return np.array([10.0, 1e12, 1e12, *range_bounds(params)])


# control log columns
C_PHI_CMD, C_PHI_POS, C_PHI_APP, C_DE_CMD, C_DE_POS, C_DE_APP = range(6)
N_CTRL_LOG = 6

# the output rows: state (the vehicle's flight layout, ``n`` entries), controls
# (C_PHI_CMD...), per-channel effectiveness, controller log; the offsets of a layout of
# ``n`` states are :func:`offsets` (the constants are the flexible vehicle's, n = 11)
O_X = 0


def row_offsets(n):
    """``(O_U, O_F, O_LOG, N_OUT)`` of the output rows of a vehicle with ``n`` flight states."""
    o_u = O_X + n
    o_f = o_u + N_CTRL_LOG
    o_log = o_f + 2
    return o_u, o_f, o_log, o_log + N_LOG


offsets = kernel(row_offsets, inline=True)  # the same, in the compiled loop
O_U, O_F, O_LOG, N_OUT = row_offsets(N_STATES)


def new_output(rows: int, n_states: int = N_STATES) -> np.ndarray:
    """An output block for :func:`run_closed_loop` of a vehicle with ``n_states`` flight
    states (its rows are written by the loop; a block shorter than the run keeps the last
    rows' data in its last row)."""
    return np.empty((rows, row_offsets(n_states)[3]))


def split_output(out: np.ndarray, n_states: int = N_STATES):
    """Views ``(xs, us, fs, logs)`` of an output block: state, controls, effectiveness, log."""
    o_u, o_f, o_log, n_out = row_offsets(n_states)
    if out.shape[-1] != n_out:
        raise ValueError(f"an output block of {n_states} states has {n_out} columns, not {out.shape[-1]}")
    return out[:, O_X:o_u], out[:, o_u:o_f], out[:, o_f:o_log], out[:, o_log:n_out]


@kernel(inline=True)
def check_state(x, ref, p, bounds):
    """0 when the state is sane, else a divergence code of :data:`STATUS`."""
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            return 1
    if abs(x[X.theta] - x[X.gamma]) > bounds[B_ALPHA]:
        return 2
    if abs(x[X.gamma]) > ANGLE_LIMIT:
        return 8
    if abs(x[X.h] - ref[R.h]) > bounds[B_H_ERR]:
        return 3
    if abs(x[X.V] - ref[R.V]) > bounds[B_V_ERR]:
        return 4
    if x[X.V] < bounds[B_V_LO] or x[X.V] > bounds[B_V_HI]:
        return 5
    if x[X.h] < bounds[B_H_LO] or x[X.h] > bounds[B_H_HI]:
        return 6
    return 0


_LOOPS: dict = {}

#: The elements of the loop besides the controller: the plant's step, the sensors and the
#: actuators, each a kernel the loop is compiled with (``elements=`` replaces any of them by
#: a kernel of the same signature: a new flight-condition element is a kernel, not an edit
#: of the loop).  Their signatures:
#:
#: * ``plant``: ``(x, u_applied, p, h, tmp)``, one step of ``h`` s in place on ``x``;
#: * ``sense``: ``(k, t, x, noise, sens, sstate, faults, fstate, draws, xm, mode)``, the
#:   measured state ``xm`` at sample ``k``;
#: * ``actuate``: ``(t, u_in, faults, fstate, act, act_state, pos_out, applied_out, eff_out)``,
#:   one plant step of both actuator channels with their faults.
ELEMENTS = {"plant": rk4_step, "sense": sense, "actuate": actuate}


class PlantBlock(NamedTuple):
    """The plant: its state (updated in place), packed parameters, RK4 scratch."""

    x: Any
    p: Any
    tmp: Any


class ControlBlock(NamedTuple):
    """The controller: its model's packed parameters, its parameters and state."""

    pn: Any
    cp: Any
    cs: Any


class ActuatorBlock(NamedTuple):
    """The actuators and the transport delay: table, states, the held command and its
    positions, the delay line (lengths in plant steps, ring buffer, head, output)."""

    act: Any
    act_state: Any
    u_cmd: Any
    u_pos: Any
    u_app: Any
    u_meas: Any
    u_eff: Any
    lengths: Any
    buf: Any
    head: Any
    u_del: Any
    has_delay: bool


class SensorBlock(NamedTuple):
    """The sensors: noise table, sensor table and state, noise-fault draws, the measured
    state, the mode (:func:`~hyperftc.faults.sensors.sensor_mode`)."""

    noise: Any
    sens: Any
    sstate: Any
    draws: Any
    xm: Any
    mode: int


class RunBlock(NamedTuple):
    """The run: reference table, faults and their state, sample time, plant sub-steps,
    divergence bounds."""

    refs: Any
    faults: Any
    fstate: Any
    dt: float
    n_sub: int
    bounds: Any


class OutputBlock(NamedTuple):
    """Where the run goes: the output rows, the metrics accumulator, the elevator column."""

    out: Any
    acc: Any
    de_col: Any


def _element_kernels(elements: Mapping | None) -> dict:
    """The loop's element kernels: :data:`ELEMENTS` with ``elements`` in place."""
    if not elements:
        return dict(ELEMENTS)
    unknown = sorted(set(elements) - set(ELEMENTS))
    if unknown:
        from hyperftc.errors import ConfigError

        raise ConfigError(f"unknown loop element(s) {', '.join(unknown)}; the loop's elements "
                          f"are {', '.join(ELEMENTS)}")
    return {**ELEMENTS, **elements}


def _controller_name(step) -> str:
    """The name of the registered controller whose kernel is ``step`` (for messages)."""
    from hyperftc.controllers.registry import available, controller_class

    for name in available():
        try:
            cls = controller_class(name)
        except Exception:  # noqa: BLE001 - a broken registration names nothing here
            continue
        if getattr(cls, "step", None) is step:
            return getattr(cls, "name", name)
    return getattr(getattr(step, "py_func", step), "__name__", "this controller")


def sample_loop(step, compiled: bool = True, elements: Mapping | None = None):
    """The sample loop compiled with the controller kernel ``step`` and the element kernels
    (:data:`ELEMENTS`, with ``elements`` in place), cached per combination."""
    kernels = _element_kernels(elements)
    key = (step, *(kernels[k] for k in ELEMENTS))
    fn = _LOOPS.get(key)
    if fn is None:
        fn = _LOOPS[key] = specialise(_run_samples, refcount=False, controller_step=step,
                                      plant_step=kernels["plant"], sense_state=kernels["sense"],
                                      actuate_inputs=kernels["actuate"])
    return fn if compiled else pure_python(fn)


def run_closed_loop(step, x0, u0, p, pn, cp, cs, refs, faults, act, *, noise, dt, n_sub, bounds, out,
                    compiled: bool = True, delay=None, sensors=None, sensor_draws=None,
                    acc=None, de_col=None, label=None, elements: Mapping | None = None):
    """Simulate ``refs.shape[0] - 1`` samples into ``out``; returns ``(status, n_rows)``.

    ``step`` is the controller's kernel (``type(controller).step``), sampled with
    ``(cp, cs, pn, t, x_measured, ref, u_measured, u_out, log)``.  Row k of the output block
    ``out`` (:func:`new_output`, ``N_OUT`` columns; split it with :func:`split_output`) is
    at t = k dt: the state, the controls (:data:`C_PHI_CMD`...), the per-channel
    effectiveness and the controller log.  One block keeps the writes of a sample
    together, and one allocation per run lets the allocator reuse memory from run to run.
    Rows beyond ``n_rows`` are left untouched.  ``cs`` is updated in place.

    The run's metrics are accumulated as it goes into ``acc``
    (:func:`~hyperftc.simulation.streaming.new_accumulator`; default: a throw-away one), so
    a run need not keep its history: with a one-row ``out`` (every sample writes its last
    row) only ``acc`` and, if given, ``de_col`` (the elevator position at each sample, NaN
    on a row without controls: the input of the high-frequency content) are kept.

    ``act`` is the actuator table (:func:`~hyperftc.faults.actuators.actuator_table`, built
    for the plant step ``dt / n_sub``); ``delay`` the transport delay of each channel in
    plant steps (default none); ``sensors`` the sensor table
    (:func:`~hyperftc.faults.sensors.sensor_table`, default: every state measured exactly);
    ``sensor_draws`` the standard normal draws of ``noise`` sensor faults.  Every work array
    (the delay line's ring buffer too) is allocated here: the compiled loop allocates nothing.

    ``elements`` replaces element kernels of the loop (:data:`ELEMENTS`: ``plant``,
    ``sense``, ``actuate``) by kernels of the same signature; the loop is compiled (once)
    with them.

    When the loop is compiled here (the first run of this controller class on an install: a
    cache miss), it says so once on stderr, naming the controller ``label`` (default: the
    registered controller whose kernel ``step`` is); see docs/simulation.md.
    """
    x = np.array(x0, dtype=np.float64)
    if out.shape[-1] != row_offsets(x.shape[0])[3]:
        raise ValueError(f"the output block has {out.shape[-1]} columns; a run of {x.shape[0]} "
                         f"states needs {row_offsets(x.shape[0])[3]} (new_output)")
    if len(bounds) != B_H_HI + 1:
        raise ValueError(f"bounds has {len(bounds)} entries, not {B_H_HI + 1} (SimOptions.bounds)")
    u_meas = np.array(u0[:2], dtype=np.float64)  # actuators start at the initial (trim) position
    lengths = np.zeros(2, dtype=np.int64) if delay is None else np.asarray(delay, dtype=np.int64)
    buf = np.empty((2, max(1, int(lengths.max()))))
    buf[0, :] = u_meas[0]  # the delay line holds the trim command before t = 0
    buf[1, :] = u_meas[1]
    sens = sensor_table() if sensors is None else sensors
    draws = np.zeros((0, faults.shape[0])) if sensor_draws is None else sensor_draws
    if acc is None:
        acc = new_accumulator(math.inf, (0.0, 0.0, 0.0, 0.0))
    col = np.empty(0) if de_col is None else de_col
    if col.shape[0] and col.shape[0] < refs.shape[0]:
        raise ValueError("de_col is shorter than the run")
    fn = sample_loop(step, compiled, elements)
    plant = PlantBlock(x, p, np.empty_like(x))
    ctrl = ControlBlock(pn, cp, cs)
    actuators = ActuatorBlock(act, actuator_state(u_meas), np.zeros(2), np.zeros(2), np.zeros(2), u_meas,
                              np.ones(2), lengths, buf, np.zeros(2, dtype=np.int64), np.zeros(2),
                              bool(lengths.any()))
    sensing = SensorBlock(noise, sens, x.copy(), draws, np.empty_like(x), int(sensor_mode(sens, faults)))
    run = RunBlock(refs, faults, np.full(faults.shape[0], np.nan), float(dt), int(n_sub), bounds)
    output = OutputBlock(out, acc, col)
    with compile_notice(fn, lambda: f"compiling the closed loop for "
                                    f"{label or _controller_name(step)}, once per install"):
        return fn(plant, ctrl, actuators, sensing, run, output)


def _run_samples(plant, ctrl, actuators, sensing, run, output):
    """The sample loop of :func:`run_closed_loop`, on the blocks it was given.

    A template: :func:`sample_loop` compiles it with ``controller_step`` bound to one
    controller's kernel and ``plant_step``, ``sense_state`` and ``actuate_inputs`` to the
    element kernels (:data:`ELEMENTS`).  Every kernel it calls is inlined, and it is compiled
    without reference counting (``refcount=False``, see :func:`~hyperftc.numerics.kernel`),
    so it must not allocate.
    """
    x, p, tmp = plant.x, plant.p, plant.tmp
    pn, cp, cs = ctrl.pn, ctrl.cp, ctrl.cs
    act, act_state, u_cmd, u_pos, u_app = (actuators.act, actuators.act_state, actuators.u_cmd,
                                           actuators.u_pos, actuators.u_app)
    u_meas, u_eff, lengths, buf, head = (actuators.u_meas, actuators.u_eff, actuators.lengths,
                                         actuators.buf, actuators.head)
    u_del, has_delay = actuators.u_del, actuators.has_delay
    noise, sens, sstate, draws, xm, smode = (sensing.noise, sensing.sens, sensing.sstate,
                                             sensing.draws, sensing.xm, sensing.mode)
    refs, faults, fstate, dt, n_sub, bounds = run.refs, run.faults, run.fstate, run.dt, run.n_sub, run.bounds
    out, acc, de_col = output.out, output.acc, output.de_col
    n_steps = refs.shape[0] - 1
    last = out.shape[0] - 1
    n_x = x.shape[0]
    o_u, o_f, o_log, n_out = offsets(n_x)
    keep_de = de_col.shape[0] > 0
    h = dt / n_sub
    status = 0
    for k in range(n_steps + 1):
        t = k * dt
        ref = refs[k]
        row = out[min(k, last)]
        for i in range(n_x):
            row[O_X + i] = x[i]
        status = check_state(x, ref, p, bounds)
        if status == 0:
            sense_state(k, t, x, noise, sens, sstate, faults, fstate, draws, xm, smode)  # type: ignore[name-defined]  # noqa: F821 - an element kernel, bound per loop
            log = row[o_log:n_out]
            for j in range(N_LOG):
                log[j] = 0.0  # columns a controller does not use stay 0
            controller_step(cp, cs, pn, t, xm, ref, u_meas, u_cmd, log)  # type: ignore[name-defined]  # noqa: F821 - bound per controller
            if not (math.isfinite(u_cmd[0]) and math.isfinite(u_cmd[1])):
                status = 7
        if status != 0:
            # no controls at this row: NaN from the controls on (and the log too when the
            # state itself failed: the controller was not sampled); one accumulate for both
            for j in range(o_u, o_log if status == 7 else n_out):
                row[j] = np.nan
            accumulate(acc, t, x, ref, np.nan, np.nan, np.nan)
            if keep_de:
                de_col[k] = np.nan
            return status, k + 1
        for s in range(n_sub):
            u_in = u_cmd
            if has_delay:
                delay_line(u_cmd, buf, head, lengths, u_del)
                u_in = u_del
            actuate_inputs(t + s * h, u_in, faults, fstate, act, act_state, u_pos, u_app, u_eff)  # type: ignore[name-defined]  # noqa: F821 - an element kernel, bound per loop
            if s == 0:
                row[o_u + C_PHI_CMD] = u_cmd[0]
                row[o_u + C_PHI_POS] = u_pos[0]
                row[o_u + C_PHI_APP] = u_app[0]
                row[o_u + C_DE_CMD] = u_cmd[1]
                row[o_u + C_DE_POS] = u_pos[1]
                row[o_u + C_DE_APP] = u_app[1]
                row[o_f] = u_eff[0]
                row[o_f + 1] = u_eff[1]
                accumulate(acc, t, x, ref, u_pos[0], u_pos[1], u_cmd[1])
                if keep_de:
                    de_col[k] = u_pos[1]
                if k == n_steps:
                    break
            plant_step(x, u_app, p, h, tmp)  # type: ignore[name-defined]  # noqa: F821 - an element kernel, bound per loop
        u_meas[0] = u_pos[0]
        u_meas[1] = u_pos[1]
    return status, n_steps + 1
