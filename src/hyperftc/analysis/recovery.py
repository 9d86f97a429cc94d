"""The best recovery from a step loss of elevator effectiveness, as an optimal-control
problem (docs/ceiling.md §2-3).

:class:`RecoveryProblem` asks whether *some* admissible command history keeps the
vehicle within the sweeps' success criterion after a step loss ``n`` at the onset and
brings it, at the horizon's end, close to the faulted quasi-steady trim on the
reference.  Admissible: the full plant (11 states, the elastic modes included), the
flight conditions' actuators with their position and rate limits and the transport
delay (a command issued at sample k reaches the actuator ``delay`` later), the commands
of the fault-free flight until the loss is known (onset + latency), then any command,
one per controller sample (held over the sample, as the loop holds it).

Direct multiple shooting (nodes every ``interval`` samples, the sample map of
:mod:`hyperftc.analysis.transcription` between them) over a transient ``horizon`` that
ends in a tight box around the faulted trim, solved by IPOPT through CasADi; the replay
(:func:`hyperftc.analysis.dynamic.replay`) flies it on to the ``judged`` end.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from hyperftc.analysis.transcription import (
    N_AUG,
    N_STATES,
    actuator_coefficients,
    delayed_index,
    sample_function,
)
from hyperftc.errors import ConfigError
from hyperftc.faults.actuators import A_GAIN, A_HI, A_LO, A_RATE, S_POS, actuator_state
from hyperftc.scenarios.references import R, get_scenario
from hyperftc.simulation.criteria import Criteria
from hyperftc.vehicle.parameters import X


@dataclasses.dataclass(frozen=True)
class RecoverySettings:
    """Transcription, tolerances and solver settings (defaults and the direction in which
    each moves the bound: docs/ceiling.md §3)."""

    horizon: float = 5.0  # s after the onset: the optimal-control transient
    judged: float = 30.0  # s after the onset: the replay's end (the criterion's window opens at settle)
    terminal_V_fraction: float = 0.5  # |V - V_ref| <= this x V_tol at the transient's end
    terminal_h_fraction: float = 0.5  # |h - h_ref| <= this x h_tol
    interval: int = 10  # controller samples per shooting interval
    hold: int = 1  # samples each free command is held (1: a command every sample, as flown)
    position_margin_deg: float = 1e-3  # positions kept this far inside their limits
    rate_margin: float = 1e-3  # rates kept below (1 - rate_margin) x their limit
    criterion_margin: float = 1e-3  # errors kept below (1 - criterion_margin) x the tolerance
    terminal_gamma_deg: float = 0.02  # |gamma - gamma_ref| at the transient's end
    terminal_alpha_deg: float = 0.05  # |alpha - alpha_trim|
    terminal_Q_dps: float = 0.02  # |Q - gamma_dot_ref|
    terminal_elevator_deg: float = 0.2  # |delta_e - delta_e_trim / (1 - n)| (position)
    terminal_phi: float = 0.01  # |phi - phi_trim| (position)
    tail_tolerance: float = 2.0  # the judged end's tolerances: this x the transient's (replay)
    max_iter: int = 200  # a solve that seeks the largest loss, or starts cold
    probe_max_iter: int = 60  # a warm-started solve at one loss (beyond: not recovered)
    tol: float = 1e-7
    print_level: int = 0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ConfigError(f"recovery setting {f.name} must be a finite number >= 0, got {v!r}")
        for name in ("interval", "hold", "max_iter", "probe_max_iter"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise ConfigError(f"recovery setting {name} must be a positive integer")
        if self.horizon <= 0 or self.judged < self.horizon:
            raise ConfigError("recovery horizon must be positive and the judged end not before it")


@dataclasses.dataclass
class Recovery:
    """One solve: ``feasible`` when IPOPT met every constraint; ``commands`` (N, 2) per
    sample, ``states`` (N + 1, 15) at the samples (plant and actuator states, the loop's
    order), as the transcription computes them."""

    loss: float
    feasible: bool
    solver_status: str
    iterations: int
    seconds: float
    objective: float
    commands: np.ndarray
    states: np.ndarray
    max_violation: float


class RecoveryProblem:
    """The recovery problem of one vehicle, scenario, conditions, onset and latency;
    :meth:`solve` answers it for one loss."""

    def __init__(self, vehicle, scenario, conditions, onset: float, latency: float = 0.0,
                 criteria: Criteria = Criteria(), settings: RecoverySettings = RecoverySettings(),
                 dt: float = 0.01, n_sub: int = 1, bounds=(20.0, 5000.0, 2000.0), jit: bool = False):
        from hyperftc.conditions import as_conditions
        from hyperftc.vehicle.model import require_flexible

        require_flexible(vehicle, "the recovery problem (dynamic ceiling)")
        self.vehicle = vehicle
        self.scenario = get_scenario(scenario, vehicle)
        self.conditions = as_conditions(conditions)
        self.criteria = criteria
        self.settings = settings
        self.dt, self.n_sub, self.jit = float(dt), int(n_sub), bool(jit)
        self.onset, self.latency = float(onset), float(latency)
        self.h = self.dt / self.n_sub
        s = settings
        n = s.horizon / self.dt
        if abs(n - round(n)) > 1e-9 * n:
            raise ConfigError(f"horizon {s.horizon:g} s is not a whole number of samples")
        self.N = int(round(n))
        if self.N % (s.interval * 1) or (s.interval % s.hold and s.hold % s.interval):
            raise ConfigError("the horizon must be a whole number of shooting intervals, and the "
                              "command hold a divisor or multiple of the interval")
        self.M = self.N // s.interval
        if not 0.0 <= self.latency < s.horizon:
            raise ConfigError(f"latency must be in [0, {s.horizon:g}) s, got {latency!r}")
        self.k_latency = int(math.ceil(self.latency / self.dt - 1e-9))
        if s.judged < criteria.settle:
            raise ConfigError(f"judged end {s.judged:g} s comes before the criterion's judging "
                              f"window opens (settle {criteria.settle:g} s)")
        nj = s.judged / self.dt
        if abs(nj - round(nj)) > 1e-9 * nj:
            raise ConfigError(f"judged end {s.judged:g} s is not a whole number of samples")
        self.N_judged = int(round(nj))
        self.k_settle = int(math.ceil(criteria.settle / self.dt - 1e-9))
        self.alpha_max, self.h_err_max, self.V_err_max = math.radians(bounds[0]), bounds[1], bounds[2]
        params = vehicle.params
        self.act = self.conditions.actuator_table(params, self.h)
        self.lags = [int(v) for v in self.conditions.delay_steps(self.h)]
        self.t = self.onset + np.arange(self.N + 1) * self.dt
        self.refs = self.scenario(self.t)
        self.refs_judged = self.scenario(self.onset + np.arange(self.N_judged + 1) * self.dt)
        self._start()
        self._build()

    # --- the fault-free flight at the onset ----------------------------------------------
    def reference_trim(self, t: float):
        """The quasi-steady trim on the reference at time ``t`` (with its acceleration and
        flight-path rate), and the flight-path rate."""
        r = self.scenario(np.array([t]))[0]
        V, Vd, h, hd, hdd = r[R.V], r[R.V_dot], r[R.h], r[R.h_dot], r[R.h_ddot]
        gamma = math.asin(max(-1.0, min(1.0, hd / V)))
        gdot = (hdd * V - hd * Vd) / (V * V * math.cos(gamma))
        tr = self.vehicle.trim(float(V), float(h), gamma, check_limits=False,
                               acceleration=float(Vd), flight_path_rate=float(gdot))
        return tr, gdot

    def _start(self):
        tr, gdot = self.reference_trim(self.onset)
        self.trim0 = tr
        self.u0 = np.array(tr.control[:2], float)
        z0 = np.empty(N_AUG)
        z0[:N_STATES] = tr.state
        z0[N_STATES:] = actuator_state(self.u0)
        self.z0 = z0
        trims = [self.reference_trim(float(t))[0] for t in self.t[::self.settings.interval]]
        self.guess_states = np.array([tr_.state for tr_ in trims])  # (M + 1, 11)
        self.guess_controls = np.array([tr_.control[:2] for tr_ in trims])
        self.trim_end, self.gdot_end = self.reference_trim(float(self.t[-1]))
        self.trim_judged, self.gdot_judged = self.reference_trim(self.onset + self.settings.judged)

    def tail(self, loss: float) -> tuple[np.ndarray, np.ndarray]:
        """The faulted quasi-steady trims on the reference from the transient's end to the
        judged end, one a second and linear between: states (11) and commands (the trim's
        fuel ratio, its elevator over gain x (1 - loss)) at samples N .. N_judged."""
        k = np.arange(self.N, self.N_judged + 1)
        tk = self.onset + k * self.dt
        grid = np.unique(np.concatenate([np.arange(tk[0], tk[-1], 1.0), [tk[-1]]]))
        trims = [self.reference_trim(float(t))[0] for t in grid]
        states = np.column_stack([np.interp(tk, grid, [tr.state[i] for tr in trims])
                                  for i in range(N_STATES)])
        g = self.act[1, A_GAIN] * (1.0 - loss)
        cmds = np.column_stack([np.interp(tk, grid, [tr.phi for tr in trims]),
                                np.interp(tk, grid, [tr.delta_e / g for tr in trims])])
        return states, cmds

    # --- the NLP ------------------------------------------------------------------------
    def _build(self):
        from hyperftc.analysis.transcription import _casadi

        ca = _casadi()
        s, N, M, m, ns = self.settings, self.N, self.M, self.settings.interval, self.n_sub
        S = sample_function(ns, self.jit)
        consts = (ca.DM(self.vehicle.packed), ca.DM(actuator_coefficients(self.act)), self.h)
        z = ca.MX.sym("z", N_AUG)
        cmds = ca.MX.sym("cmds", 2, m * ns)
        eff = ca.MX.sym("eff", 2)
        zs, ps = [], []
        zk = z
        for k in range(m):
            zs.append(zk)
            zk, pos = S(zk, cmds[:, k * ns:(k + 1) * ns], eff, *consts)
            ps.append(pos)
        interval = ca.Function("interval", [z, cmds, eff], [zk, ca.horzcat(*zs), ca.horzcat(*ps)])
        if not self.jit:
            interval = interval.expand()
        self._interval_map = interval.map(M, "serial")
        # scales of the state deviations (decision variables are scaled deviations from the guess)
        scale = np.ones(N_AUG)
        scale[X.V], scale[X.h] = 10.0, 50.0
        scale[[X.gamma, X.theta]] = 0.01
        scale[X.Q] = 0.05
        for i in (X.eta1, X.eta2, X.eta3):
            scale[i] = max(0.05 * abs(self.trim0.state[i]), 1e-3)
            scale[i + 1] = 10.0 * scale[i]
        scale[N_STATES:N_STATES + 2] = (0.01, 0.01)
        scale[N_STATES + 2:] = (0.1, 0.5)
        self.scale = scale

        opti = ca.Opti()
        self.opti = opti
        dZ = opti.variable(N_AUG, M)  # nodes 1..M
        guess = np.empty((N_AUG, M + 1))
        guess[:N_STATES] = self.guess_states.T
        guess[N_STATES:N_STATES + 2] = self.guess_controls.T
        guess[N_STATES + 2:] = 0.0
        self._guess_nodes = guess
        Z = ca.horzcat(ca.DM(self.z0), ca.DM(guess[:, 1:]) + ca.DM(scale) * dZ)
        n_free = N - self.k_latency
        n_vars = -(-n_free // s.hold)
        Uv = opti.variable(2, n_vars)
        fixed = np.repeat(self.u0[:, None], self.k_latency, axis=1)
        cols = [Uv[:, j // s.hold] for j in range(n_free)]
        U = ca.horzcat(ca.DM(fixed), *cols) if self.k_latency else ca.horzcat(*cols)
        pad = max(self.lags) // ns + 1
        Uext = ca.horzcat(ca.DM(np.repeat(self.u0[:, None], pad, axis=1)), U)
        rows = []
        for c in range(2):
            idx = [delayed_index(k, j, ns, self.lags[c]) + pad for k in range(N) for j in range(ns)]
            rows.append(Uext[c, idx])
        Cmd = ca.vertcat(*rows)  # (2, N * ns): the command reaching each actuator at each plant step
        cmd_blocks = ca.horzcat(*[Cmd[:, i * m * ns:(i + 1) * m * ns] for i in range(M)])
        # the loss: a variable between two parameters (equal: a feasibility problem at that
        # loss; apart: the largest loss is sought, with the objective below as a regulariser)
        self.loss_var = opti.variable()
        self.loss_lo, self.loss_hi, self.seek = opti.parameter(), opti.parameter(), opti.parameter()
        opti.subject_to(opti.bounded(self.loss_lo, self.loss_var, self.loss_hi))
        eff_v = ca.vertcat(1.0, 1.0 - self.loss_var)
        Znext, Zs, Ps = self._interval_map(Z[:, :M], cmd_blocks, ca.repmat(eff_v, 1, M))
        opti.subject_to(ca.vec(Znext - Z[:, 1:]) == 0)
        samples = ca.horzcat(Zs, Z[:, M])  # (15, N + 1): the state at every sample
        self._samples = samples
        # actuator positions and rates, strictly inside the limits
        act = self.act
        dpos = math.radians(s.position_margin_deg)
        for c in range(2):
            lo, hi = act[c, A_LO], act[c, A_HI]
            mc = dpos if c == 1 else 1e-4 * (hi - lo)
            opti.subject_to(opti.bounded(lo + mc, Uv[c, :], hi - mc))
            opti.subject_to(opti.bounded(lo + mc, Ps[c, :], hi - mc))
            if act[c, A_RATE] > 0.0:
                prev = ca.horzcat(ca.DM([[self.z0[N_STATES + S_POS + c]]]), Ps[c, :-1])
                lim = act[c, A_RATE] * self.h * (1.0 - s.rate_margin)
                opti.subject_to(opti.bounded(-lim, Ps[c, :] - prev, lim))
        # the loop's divergence bounds at every sample, the criterion in its window
        Ve = samples[X.V, :] - ca.DM(self.refs[:, R.V]).T
        he = samples[X.h, :] - ca.DM(self.refs[:, R.h]).T
        alpha = samples[X.theta, :] - samples[X.gamma, :]
        opti.subject_to(opti.bounded(-self.alpha_max, alpha, self.alpha_max))
        opti.subject_to(opti.bounded(-self.h_err_max, he, self.h_err_max))
        opti.subject_to(opti.bounded(-self.V_err_max, Ve, self.V_err_max))
        cm = 1.0 - s.criterion_margin
        ks = self.k_settle
        if ks <= N:
            opti.subject_to(opti.bounded(-cm * self.criteria.V_tol, Ve[ks:], cm * self.criteria.V_tol))
            opti.subject_to(opti.bounded(-cm * self.criteria.h_tol, he[ks:], cm * self.criteria.h_tol))
        fV, fh = s.terminal_V_fraction * self.criteria.V_tol, s.terminal_h_fraction * self.criteria.h_tol
        opti.subject_to(opti.bounded(-fV, Ve[N], fV))
        opti.subject_to(opti.bounded(-fh, he[N], fh))
        # the end: close to the faulted quasi-steady trim on the reference, rates bounded
        te = self.trim_end
        zN = Z[:, M]
        r_end = self.refs[-1]
        gamma_ref = math.asin(max(-1.0, min(1.0, r_end[R.h_dot] / r_end[R.V])))
        gain_e = act[1, A_GAIN]
        de_end = te.delta_e / (gain_e * (1.0 - self.loss_var))
        ends = [(zN[X.gamma] - gamma_ref, math.radians(s.terminal_gamma_deg)),
                (zN[X.theta] - zN[X.gamma] - te.alpha, math.radians(s.terminal_alpha_deg)),
                (zN[X.Q] - self.gdot_end, math.radians(s.terminal_Q_dps)),
                (zN[N_STATES + S_POS + 1] - de_end, math.radians(s.terminal_elevator_deg)),
                (zN[N_STATES + S_POS] - te.phi, s.terminal_phi)]
        for dev, tol in ends:
            opti.subject_to(opti.bounded(-tol, dev, tol))
        J_end = sum((dev / tol) ** 2 for dev, tol in ends)
        # objective: the errors in units of their tolerances, and the command's increments
        J = ca.sumsqr(Ve / self.criteria.V_tol) + ca.sumsqr(he / self.criteria.h_tol)
        dU = ca.horzcat(U[:, 1:] - U[:, :-1])
        J = J / (N + 1) + 1e-2 * ca.sumsqr(dU[1, :] / math.radians(1.0)) / N \
            + 1e-2 * ca.sumsqr(dU[0, :] / 0.01) / N + J_end  # the end pulled to the trim itself
        opti.minimize(J * (1.0 - self.seek) + self.seek * (1e-3 * J - self.loss_var))
        self._dZ, self._Uv, self._U = dZ, Uv, U
        self._solver_iter = None

    def _solver(self, max_iter: int):
        if self._solver_iter != max_iter:
            s = self.settings
            self.opti.solver("ipopt", {"print_time": False},
                             {"max_iter": int(max_iter), "tol": s.tol, "print_level": s.print_level,
                              "acceptable_iter": 0, "mu_strategy": "adaptive", "sb": "yes",
                              "linear_solver": "mumps"})
            self._solver_iter = max_iter

    def initial_guess(self, loss: float):
        """Nodes on the reference trims; commands at the faulted trims' elevator."""
        Uv = np.empty((2, self._Uv.shape[1]))
        gain_e = self.act[1, A_GAIN]
        de = self.guess_controls[:, 1] / (gain_e * (1.0 - loss))
        k_nodes = np.arange(self.M + 1) * self.settings.interval
        k_vars = self.k_latency + np.arange(Uv.shape[1]) * self.settings.hold
        Uv[0] = np.interp(k_vars, k_nodes, self.guess_controls[:, 0])
        Uv[1] = np.interp(k_vars, k_nodes, de)
        lo, hi = self.act[1, A_LO], self.act[1, A_HI]
        Uv[1] = np.clip(Uv[1], lo + 1e-3, hi - 1e-3)
        return np.zeros((N_AUG, self.M)), Uv

    def solve(self, loss: float, warm: Recovery | None = None, upto: float | None = None) -> Recovery:
        """Solve for one loss (``warm``: a solution of a nearby loss to start from); with
        ``upto``, seek the largest loss in [loss, upto] instead."""
        opti = self.opti
        opti.set_value(self.loss_lo, float(loss))
        opti.set_value(self.loss_hi, float(loss if upto is None else upto))
        opti.set_value(self.seek, 0.0 if upto is None else 1.0)
        opti.set_initial(self.loss_var, float(loss if warm is None else max(loss, warm.loss)))
        probe = warm is not None and warm.feasible and upto is None
        self._solver(self.settings.probe_max_iter if probe else self.settings.max_iter)
        if warm is not None and warm.feasible:
            nodes = warm.states[::self.settings.interval][1:].T
            dZ = (nodes - self._guess_nodes[:, 1:]) / self.scale[:, None]
            Uv = warm.commands[self.k_latency::self.settings.hold].T
        else:
            dZ, Uv = self.initial_guess(loss)
        opti.set_initial(self._dZ, dZ)
        opti.set_initial(self._Uv, Uv)
        t0 = time.perf_counter()
        try:
            sol = opti.solve()
            ok = True
            stats = sol.stats()
            val = sol.value
        except RuntimeError:
            ok = False
            stats = opti.stats()
            val = opti.debug.value
        seconds = time.perf_counter() - t0
        status = str(stats.get("return_status", "unknown"))
        U = np.asarray(val(self._U), float).reshape(2, -1).T
        Zs = np.asarray(val(self._samples), float).T
        viol = float(_violation(opti, val))
        feasible = ok and status in ("Solve_Succeeded", "Solved_To_Acceptable_Level") and viol < 1e-6
        return Recovery(float(val(self.loss_var)), feasible, status, int(stats.get("iter_count", -1)),
                        seconds, float(val(opti.f)), U, Zs, viol)


def _violation(opti, val) -> float:
    g = np.asarray(val(opti.g), float).ravel()
    lb = np.asarray(val(opti.lbg), float).ravel()
    ub = np.asarray(val(opti.ubg), float).ravel()
    return float(max(0.0, np.max(lb - g, initial=0.0), np.max(g - ub, initial=0.0)))
