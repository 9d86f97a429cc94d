"""The sampled closed loop broken at the actuators, and its classical and disk margins.

The compiled loop is differentiated, as in :mod:`hyperftc.analysis.closedloop`, by
central differences of its one-sample map about an operating point of a run, in the
run's flight conditions (:mod:`hyperftc.conditions`, default ideal).  With the state
``z_k = (x_k, cs_k, m_(k-1), q_k)`` (plant, controller's internal state, the actuator
positions of the previous sample, which the controller measures, and ``q`` the
actuator side: the commands still in the delay lines and the actuators' own states,
empty with ideal actuators and no delay):

* ``(cs_(k+1), u_k) = K(x_k, cs_k, m_(k-1))``: one sample of the controller (the
  compiled loop, one row, with the conditions' sensors and the controller's model with
  its errors), ``u_k`` its command;
* ``(x_(k+1), q_(k+1), m_k) = G(x_k, q_k, u_k)``: the command held over the sample
  through the delay line and the actuator with its faults (the loop's kernels
  :func:`~hyperftc.faults.actuators.delay_line` and
  :func:`~hyperftc.faults.actuators.actuate`, each plant step, in the loop's order) and
  the plant (``n_sub`` RK4 steps of the applied positions);
* ideal actuators and no delay: ``m_k = pos_k = u_k`` and ``x_(k+1) = F(x_k, eff u_k)``
  (no limit active at the operating point).

What is linear is kept: actuator dynamics, delays, sensor choices (unmeasured states),
model errors, the faults active at the operating point.  Noise is left out (the
operating point is that of the noise-free run), and a rate or position limit active at
the operating point is refused (:class:`~hyperftc.errors.ConfigError`).

The loop is cut on each channel at one of two points, each matching how the
nonlinear margins perturb the loop (:mod:`hyperftc.analysis.margins`):

* ``"actuator"``: the command, where it enters the delay line and the actuator; the
  plant and the controller's position measurement both see it.  A transport delay of
  the command acts here (the conditions' delay line), so the delay margin and the disk
  margin are taken at this cut;
* ``"plant"``: between the actuator and the plant, ``w`` = what drives the position the
  plant sees; the controller still measures its own actuator.  A change of
  effectiveness (the conditions' input gain, a loss fault) acts here, so the gain
  margins are taken at this cut.  With actuator states the plant's actuator side is a
  copy of the controller's driven by ``w`` (the actuator side is linear, so a gain on
  its input is the same gain on the position the plant sees).

Both give ``z_(k+1) = A z_k + B w_k``, ``y_k = C z_k`` with ``y = u`` and the same
closed loop (up to the copy's stable modes) when ``w = y``.  The loop as built closes
with *positive* feedback; python-control assumes negative feedback, so the SISO loop
handed to it is ``L_c(z) = -T_c(z)`` (``T_c``: ``w_c -> y_c`` with the other channel
closed), and a gain ``k`` in the loop (the plant sees ``k`` times the signal) is the
factor its gain margin counts.  See docs/margins.md.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import warnings

import numpy as np

from hyperftc.errors import ConfigError
from hyperftc.faults.actuators import (
    A_DT,
    A_HI,
    A_LO,
    A_ORDER,
    A_RATE,
    S_POS,
    S_VEL,
    actuate,
    actuator_state,
    delay_line,
)
from hyperftc.faults.models import CHANNELS, pack_faults, parse_faults
from hyperftc.simulation import loop
from hyperftc.vehicle.dynamics import rk4_step
from hyperftc.vehicle.model import Vehicle, require_flexible
from hyperftc.vehicle.parameters import N_STATES

CUTS = ("actuator", "plant")
_CMD = (loop.C_PHI_CMD, loop.C_DE_CMD)
_POS = (loop.C_PHI_POS, loop.C_DE_POS)
_APP = (loop.C_PHI_APP, loop.C_DE_APP)


@dataclasses.dataclass
class BrokenLoop:
    """Jacobians of the sampled loop at one operating point (see the module docstring).

    ``Fx``, ``Fu``, ``Fq``: plant over one sample (state, command, actuator side), the
    faults' effectiveness included; ``K``: rows ``(cs', u)`` of the controller sample
    over ``(x, cs, m)``; ``Qq``, ``Qu``: the actuator side over one sample; ``Mq``,
    ``Mu``: the position the controller measures next (with no actuator state
    ``Mu = I``); ``eff``: the frozen effectiveness of each channel.
    """

    Fx: np.ndarray
    Fu: np.ndarray
    K: np.ndarray
    eff: np.ndarray
    dt: float
    t: float  # time of the operating point in the run, s
    state: np.ndarray  # plant state at the operating point
    Fq: np.ndarray | None = None
    Qq: np.ndarray | None = None
    Qu: np.ndarray | None = None
    Mq: np.ndarray | None = None
    Mu: np.ndarray | None = None

    def __post_init__(self):
        nx = self.Fx.shape[0]
        nq = 0 if self.Qq is None else self.Qq.shape[0]
        self.Fq = np.zeros((nx, nq)) if self.Fq is None else self.Fq
        self.Qq = np.zeros((nq, nq)) if self.Qq is None else self.Qq
        self.Qu = np.zeros((nq, 2)) if self.Qu is None else self.Qu
        self.Mq = np.zeros((2, nq)) if self.Mq is None else self.Mq
        self.Mu = np.eye(2) if self.Mu is None else self.Mu

    @property
    def n_actuator_states(self) -> int:
        return self.Qq.shape[0]

    def matrices(self, cut: str = "actuator"):
        """``(A, B, C)`` of the loop cut on both channels at ``cut`` ("actuator" or "plant")."""
        if cut not in CUTS:
            raise ConfigError(f"unknown loop cut {cut!r}; cuts are {', '.join(CUTS)}")
        nx = self.Fx.shape[0]
        nc = self.K.shape[1]  # (x, cs, m)
        ns = nc - nx - 2
        nq = self.n_actuator_states
        copy = cut == "plant" and nq > 0  # the plant's own copy of the actuator side
        n = nc + nq * (2 if copy else 1)
        im = slice(nx + ns, nc)
        qm = slice(nc, nc + nq)  # the actuator side the controller measures
        qp = slice(nc + nq, n) if copy else qm  # ... and the one the plant sees
        A = np.zeros((n, n))
        A[:nx, :nx] = self.Fx
        A[nx:nx + ns, :nc] = self.K[:ns]
        A[:nx, qp] = self.Fq
        A[qm, qm] = self.Qq
        A[im, qm] = self.Mq
        B = np.zeros((n, 2))
        B[:nx] = self.Fu
        if cut == "plant":  # the controller measures its own actuator
            A[im, :nc] = self.K[ns:] if nq == 0 else self.Mu @ self.K[ns:]
            A[qm, :nc] = self.Qu @ self.K[ns:]
            A[qp, qp] = self.Qq
            B[qp] = self.Qu
        else:  # ... which follows the cut signal
            B[im] = self.Mu
            B[qm] = self.Qu
        C = np.zeros((2, n))
        C[:, :nc] = self.K[ns:]
        return A, B, C

    def closed_loop_poles(self) -> np.ndarray:
        """Eigenvalues of the closed loop ``A + B C`` (z-plane; the actuator cut)."""
        A, B, C = self.matrices("actuator")
        return np.linalg.eigvals(A + B @ C)

    def loop(self, channel: int | str, cut: str = "actuator"):
        """``L_c(z) = -T_c(z)`` as a discrete-time ``control.StateSpace`` (negative-feedback
        convention), the loop cut at ``cut`` on channel ``c`` and closed on the other one."""
        import control

        c = _channel(channel)
        o = 1 - c
        A, B, C = self.matrices(cut)
        A = A + np.outer(B[:, o], C[o])
        return control.ss(A, B[:, [c]], -C[[c]], np.zeros((1, 1)), self.dt)

    def mimo_frequency_response(self, omega: np.ndarray, cut: str = "actuator") -> np.ndarray:
        """``L(e^(j omega dt)) = -C (zI - A)^-1 B``, shape (len(omega), 2, 2)."""
        A, B, C = self.matrices(cut)
        n = A.shape[0]
        omega = np.asarray(omega, float)
        out = np.empty((len(omega), 2, 2), complex)
        eye = np.eye(n)
        minus_c = -C
        for lo, hi in _chunks(len(omega), n):  # the solves stacked: one LAPACK call each
            z = np.exp(1j * omega[lo:hi] * self.dt)
            try:
                out[lo:hi] = minus_c @ np.linalg.solve(_shifted(z, A), B)
            except np.linalg.LinAlgError:  # a pole on the grid: point by point, to raise there
                for i in range(lo, hi):
                    out[i] = -C @ np.linalg.solve(np.exp(1j * omega[i] * self.dt) * eye - A, B)
        return out


def _chunks(k: int, n: int):
    """``(lo, hi)`` slices of ``k`` frequency points, each a stack of (n, n) complex
    matrices of at most about 1 MB (larger stacks are no faster, and from about 4 MB
    each one is mapped and unmapped by the allocator: system time)."""
    step = max(1, (1 << 16) // max(1, n * n))
    return [(lo, min(k, lo + step)) for lo in range(0, k, step)]


def _shifted(z: np.ndarray, A: np.ndarray) -> np.ndarray:
    """The stack ``z_k I - A`` with every entry, signed zeros included, that of
    ``z_k * np.eye(n) - A`` (an entry off the diagonal is ``z_k * 0.0 - a``, on it
    ``z_k * 1.0 - a``), without multiplying the whole identity by each point."""
    n = A.shape[0]
    M = np.subtract((z * 0.0)[:, None, None], A)
    d = np.arange(n)
    M[:, d, d] = (z * 1.0)[:, None] - A[d, d]
    return M


def _stacked_horner(orig):
    """python-control's ``StateSpace.horner`` (without slycot: ``C (xI - A)^-1 B + D`` by
    one ``numpy.linalg.solve`` per point) with the points' solves stacked into one call.

    numpy solves a stack matrix by matrix with the same LAPACK routine on the same
    operands, so every value is the one the loop over points gives, to the bit
    (``tests/test_margins.py`` compares them); a stack with a singular point (a pole on the
    grid) and every case the fast path does not cover go to ``orig``, point by point."""

    def horner(self, x, warn_infinite=True):
        x_arr = np.atleast_1d(x).astype(complex, copy=False)
        if self.nstates <= 1 or x_arr.ndim != 1 or x_arr.size < 2 or _HAS_SLYCOT:
            return orig(self, x, warn_infinite)
        n = self.nstates
        out = np.empty((self.noutputs, self.ninputs, len(x_arr)), dtype=complex)
        for lo, hi in _chunks(len(x_arr), n):
            xs = x_arr[lo:hi]
            try:
                xr = np.linalg.solve(_shifted(xs, np.asarray(self.A)), self.B)
            except np.linalg.LinAlgError:
                out[:, :, lo:hi] = orig(self, xs, warn_infinite)
                continue
            out[:, :, lo:hi] = np.moveaxis(self.C @ xr + self.D, 0, -1)
        return out

    return horner


def _vector_frd_eval(orig):
    """python-control's ``FRD.eval`` of an interpolating FRD with one spline evaluation
    per element over all points instead of one per point (FITPACK evaluates each point on
    its own: the same values to the bit); other cases go to ``orig``."""
    from control.frdata import _process_frequency_response
    from scipy.interpolate import splev

    def eval(self, omega, squeeze=None):
        omega_array = np.array(omega, ndmin=1)
        if self._ifunc is None or omega_array.ndim > 1 or np.iscomplexobj(omega_array) \
                or omega_array.size < 2:
            return orig(self, omega, squeeze=squeeze)
        out = np.empty((self.noutputs, self.ninputs, len(omega_array)), dtype=complex)
        for i in range(self.noutputs):
            for j in range(self.ninputs):
                re, im = splev(omega_array, self._ifunc[i, j], der=0)
                out[i, j, :] = re + 1.0j * im
        return _process_frequency_response(self, omega, out, squeeze=squeeze)

    return eval


try:  # pragma: no cover - depends on the install
    import slycot  # noqa: F401

    _HAS_SLYCOT = True
except ImportError:
    _HAS_SLYCOT = False


@contextlib.contextmanager
def _stacked_frequency_responses():
    """Inside: python-control evaluates frequency responses with stacked solves and
    vectorised spline evaluations (:func:`_stacked_horner`, :func:`_vector_frd_eval`):
    the same numbers, about 2.5 times faster on the study's loops.  Restored on exit."""
    import control
    from control import frdata, statesp

    saved = (statesp.StateSpace.horner, frdata.FRD.eval)
    fast = getattr(control, "_hyperftc_fast", False)
    if not fast:
        statesp.StateSpace.horner = _stacked_horner(saved[0])
        frdata.FRD.eval = _vector_frd_eval(saved[1])
        control._hyperftc_fast = True
    try:
        yield
    finally:
        if not fast:
            statesp.StateSpace.horner, frdata.FRD.eval = saved
            control._hyperftc_fast = False


def _channel(channel) -> int:
    if isinstance(channel, str):
        if channel not in CHANNELS:
            raise ConfigError(f"unknown channel {channel!r}; channels are {', '.join(CHANNELS)}")
        return CHANNELS.index(channel)
    if channel not in (0, 1):
        raise ConfigError(f"channel index must be 0 (phi) or 1 (elevator), got {channel!r}")
    return int(channel)


@dataclasses.dataclass(frozen=True)
class ActuatorSide:
    """The loop between the command and the plant over one sample: each channel's delay line
    of ``lengths[c]`` plant steps and its actuator (table ``act``), ``n_sub`` plant steps.

    Its state ``q``: per channel the ``ceil(lengths[c] / n_sub)`` last commands still in
    the delay line, newest first (the held command fills the line a sample at a time),
    then the positions of the actuators with dynamics (first or second order), then the
    rates of the second-order ones.
    """

    act: np.ndarray
    lengths: np.ndarray
    n_sub: int

    @property
    def n_past(self) -> tuple[int, int]:
        return tuple(-(-int(n) // self.n_sub) for n in self.lengths)

    @property
    def positions(self) -> tuple[int, ...]:
        return tuple(c for c in range(2) if self.act[c, A_ORDER] >= 1.0)

    @property
    def rates(self) -> tuple[int, ...]:
        return tuple(c for c in range(2) if self.act[c, A_ORDER] == 2.0)

    @property
    def size(self) -> int:
        return sum(self.n_past) + len(self.positions) + len(self.rates)

    def _slot(self, c: int, j: int) -> int:
        """Entry (oldest first) of channel c's line holding the command of j samples ago."""
        return int(self.lengths[c]) - (j - 1) * self.n_sub - 1

    def unpack(self, q, act_state):
        """The delay lines (``buf``, ``head``) and actuator state of ``q`` (``act_state``
        gives the entries ``q`` does not hold)."""
        buf = np.empty((2, max(1, int(self.lengths.max()))))
        i = 0
        for c in range(2):
            n = int(self.lengths[c])
            for e in range(n):
                buf[c, e] = q[i + -(-(n - e) // self.n_sub) - 1]
            i += self.n_past[c]
        st = np.array(act_state, dtype=float)
        for c in self.positions:
            st[S_POS + c] = q[i]
            i += 1
        for c in self.rates:
            st[S_VEL + c] = q[i]
            i += 1
        return buf, np.zeros(2, dtype=np.int64), st

    def pack(self, buf, head, act_state) -> np.ndarray:
        """``q`` of the delay lines and actuator state (inverse of :meth:`unpack`)."""
        q = []
        for c in range(2):
            n = int(self.lengths[c])
            q += [buf[c, (int(head[c]) + self._slot(c, j)) % n]
                  for j in range(1, self.n_past[c] + 1)]
        q += [act_state[S_POS + c] for c in self.positions]
        q += [act_state[S_VEL + c] for c in self.rates]
        return np.array(q, dtype=float)

    def consistent(self, buf, head, q) -> bool:
        """Whether the delay lines hold the held commands ``q`` says, entry by entry."""
        ref, _, _ = self.unpack(q, np.zeros(4))
        for c in range(2):
            n = int(self.lengths[c])
            line = np.array([buf[c, (int(head[c]) + e) % n] for e in range(n)])
            if not np.array_equal(line, ref[c, :n]):
                return False
        return True

    def fly(self, x, u, buf, head, act_state, faults, fstate, p, t0, act=None, plant=True):
        """One sample after the controller as the loop runs it (simulation/loop.py): each
        plant step the held command ``u`` through the delay line and the actuators, then
        the plant's RK4 step, in place on every array given.  Returns the positions of
        each plant step, (n_sub, 2)."""
        act = self.act if act is None else act
        h = float(act[0, A_DT])  # the plant step the table is built for
        pos, app, eff, u_del = np.zeros(2), np.zeros(2), np.ones(2), np.zeros(2)
        tmp = np.empty(N_STATES)
        has_delay = bool(self.lengths.any())
        poss = np.empty((self.n_sub, 2))
        for s in range(self.n_sub):
            u_in = u
            if has_delay:
                delay_line(u, buf, head, self.lengths, u_del)
                u_in = u_del
            actuate(t0 + s * h, u_in, faults, fstate, act, act_state, pos, app, eff)
            poss[s] = pos
            if plant:
                rk4_step(x, app, p, h, tmp)
        return poss


def _free(act: np.ndarray) -> np.ndarray:
    """The actuator table without rate and position limits (the linear actuator)."""
    a = act.copy()
    a[:, A_RATE] = 0.0
    a[:, A_LO] = -np.inf
    a[:, A_HI] = np.inf
    return a


def has_actuator_states(conditions) -> bool:
    """Whether the conditions put states between command and plant (a delay or actuator
    dynamics): the plant step then matters to the linear loop, the actuator moving
    within a sample."""
    from hyperftc.conditions import as_conditions

    cond = as_conditions(conditions)
    a = cond.actuators
    return bool(cond.delay.phi > 0 or cond.delay.elevator > 0 or a.phi_wn > 0 or a.elevator_wn > 0
                or a.phi_time_constant > 0 or a.elevator_time_constant > 0)


def broken_loop(controller="pid", scenario="cruise", faults=(), t_op: float = 0.0,
                dt: float = 0.01, n_sub: int = 1, vehicle: Vehicle | None = None,
                rel_step: float = 1e-6, conditions=None, nominal: Vehicle | None = None) -> BrokenLoop:
    """Linearise the sampled loop at time ``t_op`` of a run in ``conditions`` (default ideal).

    The operating point is the state of the noise-free nonlinear closed-loop run (the
    given ``faults``) at ``t = t_op``; the faults active then are frozen on.  Delays
    must be whole plant steps ``dt / n_sub``.  ``vehicle`` is the plant (default the
    paper's), ``nominal`` the controller's model of it (default the plant).
    """
    from hyperftc.conditions import as_conditions
    from hyperftc.scenarios.references import get_scenario
    from hyperftc.simulation.simulate import check_time, get_controller

    cond = as_conditions(conditions)
    if cond.sensors.time_constant > 0:
        raise ConfigError("the linear margins do not model a sensor lag "
                          f"(sensors.time_constant = {cond.sensors.time_constant:g} s)")
    vehicle = Vehicle() if vehicle is None else vehicle
    require_flexible(vehicle, "the linear loop (linear margins)")
    scen = get_scenario(scenario, vehicle)
    nominal = cond.controller_model(vehicle if nominal is None else nominal)
    k = check_time(t_op, dt) if t_op > 0 else 0
    ctrl = get_controller(controller, scen.name)
    faults = parse_faults(faults)
    refs = scen.table(k + 1, dt)
    V0, h0, g0 = scen.initial()
    tr = vehicle.trim(V0, h0, g0)
    p, pn = vehicle.packed, nominal.packed
    cp, cs = ctrl.build(nominal, tr.state.copy(), tr.control.copy(), dt, faults)
    h = dt / n_sub
    act = cond.actuator_table(vehicle.params, h)
    side = ActuatorSide(act, cond.delay_steps(h), int(n_sub))
    sens = cond.sensor_table(dt, tr.state)
    f_all = pack_faults(faults)
    bounds = loop.free_bounds(vehicle.params)
    noise = np.zeros((0, N_STATES))
    tmp = np.empty(N_STATES)
    x = tr.state.copy()
    m = tr.control[:2].copy()
    buf, head, ast, fst = None, None, actuator_state(m), np.full(len(faults), np.nan)
    if side.size:
        buf, head, _ = side.unpack(np.zeros(side.size), ast)
        buf[0, :], buf[1, :] = m[0], m[1]  # the delay line holds the trim command before t = 0
    if k > 0:  # the run up to the operating point: the controller sampled k times
        out = loop.new_output(k)
        status, rows = loop.run_closed_loop(type(ctrl).step, x, m, p, pn, cp, cs, refs[:k],
                                            f_all, act, noise=noise, dt=dt, n_sub=n_sub,
                                            bounds=bounds, out=out,
                                            delay=side.lengths, sensors=sens,
                                            sensor_draws=np.zeros((k, len(faults))))
        if status != 0 or rows != k:
            raise ConfigError(f"the run diverged before the operating point t = {t_op:g} s "
                              f"({loop.STATUS[int(status)][1]})")
        xs, us, _, _ = loop.split_output(out)
        x = xs[k - 1].copy()
        if side.size == 0:
            u_app = us[k - 1, list(_APP)].copy()
            for _ in range(n_sub):
                rk4_step(x, u_app, p, h, tmp)
            m = us[k - 1, list(_POS)].copy()
        else:  # replay the actuator side on the run's commands, flying the last sample
            for j in range(k):
                poss = side.fly(x, us[j, list(_CMD)].copy(), buf, head, ast, f_all, fst, p,
                                j * dt, plant=j == k - 1)
            m = poss[-1].copy()
    on = [i for i, f in enumerate(faults) if f.onset <= t_op and (f.end is None or t_op < f.end)]
    active = [dataclasses.replace(faults[i], onset=0.0, end=None) for i in on]
    f_arr = pack_faults(active)  # the faults active at t_op, on from t = 0 of one-sample runs
    ref = np.ascontiguousarray(refs[k:k + 1])
    nx, ns = N_STATES, cs.size
    draws = np.zeros((1, len(active)))

    def sample(z):
        """(cs', u, pos, eff) of one controller and actuator sample at state z."""
        c = z[nx:nx + ns].copy()
        o = loop.new_output(1)
        loop.run_closed_loop(type(ctrl).step, z[:nx], z[nx + ns:nx + ns + 2], p, pn, cp, c, ref,
                             f_arr, act, noise=noise, dt=dt, n_sub=n_sub, bounds=bounds, out=o,
                             sensors=sens,
                             sensor_draws=draws)
        _, us1, fs1, _ = loop.split_output(o)
        return np.concatenate([c, us1[0, list(_CMD)]]), us1[0, list(_POS)], fs1[0].copy()

    z0 = np.concatenate([x, cs, m])
    k0, pos0, eff = sample(z0)
    K = np.column_stack([_diff(lambda z: sample(z)[0], z0, j, rel_step) for j in range(z0.size)])
    if side.size == 0:
        if not np.allclose(pos0, k0[ns:], rtol=0.0, atol=1e-12):
            raise ConfigError(f"an actuator is at its limit at t = {t_op:g} s: the loop cannot be "
                              "linearised there")
        u0 = eff * pos0

        def plant(xv, u):
            xn = xv.copy()
            for _ in range(n_sub):
                rk4_step(xn, u, p, h, tmp)
            return xn

        Fx = np.column_stack([_diff(lambda xv: plant(xv, u0), x, j, rel_step) for j in range(nx)])
        Fu = np.column_stack([_diff(lambda u: plant(x, u), u0, j, rel_step) for j in range(2)])
        return BrokenLoop(Fx, Fu * eff[None, :], K, eff, float(dt), float(k * dt), x)
    return _with_actuator_side(side, x, k0[ns:], buf, head, ast, f_arr, fst[on], p, dt, K, eff,
                               k, t_op, rel_step)


def _diff(f, v0, j, rel_step):
    """Central difference of ``f`` along component ``j`` of ``v0``."""
    d = rel_step * max(1.0, abs(v0[j]))
    vp = v0.copy()
    vm = v0.copy()
    vp[j] += d
    vm[j] -= d
    return (f(vp) - f(vm)) / (2 * d)


def _with_actuator_side(side, x, u0, buf, head, ast, f_arr, fst, p, dt, K, eff, k, t_op,
                        rel_step) -> BrokenLoop:
    """The BrokenLoop with delay lines or actuator dynamics: ``G`` differentiated through
    the loop's kernels with the limits removed, after checking that they are inactive."""
    q0 = side.pack(buf, head, ast)
    if not side.consistent(buf, head, q0):
        raise ConfigError("the delay line does not hold whole samples of the held command")
    nx, nq = x.size, q0.size
    fst = fst.copy()

    def run(xv, q, u, act=None):
        """(x', q', m') and the positions of each plant step."""
        b, hd, st = side.unpack(q, ast)
        xn = xv.copy()
        poss = side.fly(xn, u.copy(), b, hd, st, f_arr, fst, p, 0.0, act)
        return np.concatenate([xn, side.pack(b, hd, st), poss[-1]]), poss

    real = run(x, q0, u0)[1]  # with the limits; also sets the value of a stuck actuator
    free_act = _free(side.act)
    no_rate = side.act.copy()
    no_rate[:, A_RATE] = 0.0
    no_rate = run(x, q0, u0, no_rate)[1]
    active = []
    for name, a, b in (("rate", real, no_rate), ("position", no_rate, run(x, q0, u0, free_act)[1])):
        for c in range(2):
            if not np.allclose(a[:, c], b[:, c], rtol=0.0, atol=1e-12):
                active.append(f"{CHANNELS[c]} {name}")
    if active:
        raise ConfigError(f"an actuator limit is active at t = {t_op:g} s ({', '.join(active)}; "
                          f"commands {', '.join(f'{v:.4g}' for v in u0)}): the loop cannot be "
                          "linearised there")
    v0 = np.concatenate([x, q0, u0])

    def g(v):
        return run(v[:nx], v[nx:nx + nq], v[nx + nq:], free_act)[0]

    J = np.column_stack([_diff(g, v0, j, rel_step) for j in range(v0.size)])
    # rows (x', q', m'), columns (x, q, u): the same slices
    ix, iq, iu = slice(0, nx), slice(nx, nx + nq), slice(nx + nq, nx + nq + 2)
    im = iu
    return BrokenLoop(J[ix, ix], J[ix, iu], K, eff, float(dt), float(k * dt), x,
                      Fq=J[ix, iq], Qq=J[iq, iq], Qu=J[iq, iu], Mq=J[im, iq], Mu=J[im, iu])


def frequencies(dt: float, n: int = 4000) -> np.ndarray:
    """A logarithmic grid from 1e-4 rad/s to just below the Nyquist frequency pi/dt."""
    return np.logspace(-4, math.log10(math.pi / dt), n)[:-1]


def _nominal_stable(A, B, C, tol: float) -> bool:
    cl = np.linalg.eigvals(A + B @ C)
    cl = cl[np.abs(cl - 1.0) > tol]  # exact integrators that no loop feeds back
    return bool(np.all(np.abs(cl) < 1.0))


def loop_margins(L, omega: np.ndarray | None = None, integrator_tol: float = 1e-7) -> dict:
    """Classical, delay and disk margins of a discrete SISO loop ``L`` (negative feedback).

    ``gain_margin_up``: the smallest loop-gain factor > 1 at which a closed-loop pole
    reaches the unit circle (inf: none); ``gain_margin_down``: the largest factor < 1 (0:
    none); ``phase_margin_deg`` and ``crossover_rad_s`` of the gain crossover with the
    smallest delay margin; ``time_delay_margin_s`` = min over gain crossovers of
    ``PM_i / omega_i``; the disk margin ``disk_margin`` (alpha, balanced skew 0; Seiler,
    Packard & Gahinet 2020) with its gain interval ``disk_gain_interval`` and phase
    ``disk_phase_margin_deg``; ``stable``: the nominal closed loop (margins mean nothing
    without it).  Through ``control.stability_margins`` (on the frequency response,
    plus the real axis at omega = 0 and pi/dt) and ``control.disk_margins``.
    """
    import control

    dt = float(L.dt)
    omega = frequencies(dt) if omega is None else np.asarray(omega, float)
    A, B, C = np.asarray(L.A), np.asarray(L.B), np.asarray(L.C)
    stable = _nominal_stable(A, B, -C, integrator_tol)
    with warnings.catch_warnings(), _stacked_frequency_responses():
        warnings.simplefilter("ignore")  # "singular matrix" at an exact integrator's z = 1
        resp = control.frd(L, omega)
        gm, pm, _, _, wgc, _ = control.stability_margins(resp, returnall=True)
        dm, _, dpm = control.disk_margins(L, omega, skew=0.0)
        ends = []
        for zpt in (1.0, -1.0):  # the real axis at omega = 0 and at the Nyquist frequency
            try:
                ends.append(complex(np.squeeze(L(zpt))))
            except (ZeroDivisionError, FloatingPointError, np.linalg.LinAlgError):
                pass
    gains = [float(g) for g in np.atleast_1d(gm) if np.isfinite(g) and g > 0]
    gains += [-1.0 / v.real for v in ends
              if np.isfinite(v) and abs(v.imag) < 1e-9 * max(1.0, abs(v)) and v.real < 0]
    up = min((g for g in gains if g > 1.0), default=math.inf)
    down = max((g for g in gains if g < 1.0), default=0.0)
    delays = [(math.radians(float(d) % 360.0) / float(w), float(d), float(w))
              for d, w in zip(np.atleast_1d(pm), np.atleast_1d(wgc))
              if np.isfinite(d) and np.isfinite(w) and w > 0]
    tdm, pm_c, wc = min(delays) if delays else (math.inf, math.inf, math.nan)
    dm = float(dm)
    lo = (1 - dm / 2) / (1 + dm / 2)
    hi = (1 + dm / 2) / (1 - dm / 2) if dm < 2 else math.inf
    return {"stable": stable, "gain_margin_up": up, "gain_margin_down": down,
            "phase_margin_deg": pm_c, "crossover_rad_s": wc, "time_delay_margin_s": tdm,
            "disk_margin": dm, "disk_gain_interval": [max(lo, 0.0), hi],
            "disk_phase_margin_deg": float(dpm)}


def common_delay_margin(bl: BrokenLoop, omega: np.ndarray | None = None) -> float:
    """The smallest delay ``tau`` that, on both channels at once (actuator cut), puts a pole
    on the unit circle: ``det(I + L(e^(jw dt)) e^(-jw tau)) = 0`` where an eigenvalue
    ``lambda_i(w)`` of the 2x2 loop has ``|lambda_i| = 1`` and ``tau = arg(-1 / lambda_i) / w``
    (mod 2 pi): the MIMO form of ``PM / omega_c``.  inf when no eigenvalue reaches 1."""
    omega = frequencies(bl.dt, 20000) if omega is None else np.asarray(omega, float)
    lam = np.linalg.eigvals(bl.mimo_frequency_response(omega, "actuator"))
    lam = lam[np.arange(len(omega))[:, None], np.argsort(np.abs(lam), axis=1)]  # by magnitude
    best = math.inf
    for b in range(2):
        mag = np.abs(lam[:, b]) - 1.0
        for i in np.nonzero(np.sign(mag[:-1]) * np.sign(mag[1:]) < 0)[0]:
            f = mag[i] / (mag[i] - mag[i + 1])
            w = omega[i] + f * (omega[i + 1] - omega[i])
            ph = np.angle(lam[i, b]) + f * _wrap(np.angle(lam[i + 1, b]) - np.angle(lam[i, b]))
            tau = ((math.pi + ph) % (2 * math.pi)) / w  # e^(-j w tau) lambda = -1
            best = min(best, tau)
    return best


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def linear_margins(controller="pid", scenario="cruise", faults=(), t_op: float = 0.0,
                   dt: float = 0.01, n_sub: int = 1, vehicle: Vehicle | None = None,
                   conditions=None, nominal: Vehicle | None = None) -> dict:
    """Margins of the linearised loop at one operating point (in ``conditions``).

    ``{"t", "state", "spectral_radius", "time_delay_margin_s" (both channels),
    "channels": {name: {"actuator": loop_margins, "plant": loop_margins}}}``.
    """
    bl = broken_loop(controller, scenario, faults, t_op, dt, n_sub, vehicle, conditions=conditions,
                     nominal=nominal)
    poles = bl.closed_loop_poles()
    poles = poles[np.abs(poles - 1.0) > 1e-7]
    out = {"t": bl.t, "V": float(bl.state[0]), "h": float(bl.state[1]),
           "spectral_radius": float(np.max(np.abs(poles))) if poles.size else 0.0,
           "time_delay_margin_s": common_delay_margin(bl), "channels": {}}
    for c, name in enumerate(CHANNELS):
        out["channels"][name] = {cut: loop_margins(bl.loop(c, cut)) for cut in CUTS}
    return out
