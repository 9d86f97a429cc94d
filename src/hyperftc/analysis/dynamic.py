"""The dynamic ceiling: the largest step loss of elevator effectiveness from which *some*
admissible command history recovers the vehicle (docs/ceiling.md).

:func:`dynamic_ceiling` bisects the loss on a grid (0.01 by default) with the optimal
recovery of :mod:`hyperftc.analysis.recovery` as its oracle.  A loss counts as
recoverable only when the optimiser's trajectory, flown through the project's compiled
loop (:func:`replay`), passes the sweeps' success criterion there: the bound rests on a
run of the simulator, not on the optimiser's word.  The result is capped by the static
ceiling (:func:`~hyperftc.analysis.ceiling.loss_ceiling`) over the rest of the reference.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

import numpy as np

from hyperftc.analysis.recovery import Recovery, RecoveryProblem, RecoverySettings
from hyperftc.faults.actuators import A_GAIN, A_HI, A_LO
from hyperftc.simulation.criteria import Criteria


@dataclasses.dataclass
class ReplayResult:
    """A recovery flown through the compiled loop (docs/ceiling.md §4)."""

    status: str  # the loop's status of the open-loop replay ("ok" or "diverged")
    reason: str
    passed: bool  # the criterion holds and the end is within the terminal tolerances
    criterion: str  # the sweeps' class of the run (tolerated, velocity-only, over-rate, lost)
    terminal_ok: bool
    max_abs_velocity_error: float  # ft/s, in the judging window
    max_abs_altitude_error: float  # ft
    max_correction_deg: float  # largest |command flown - optimal command|, elevator, deg
    open_loop_departure_s: float  # when the optimal command alone leaves the criterion's band

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def _loop_run(problem: RecoveryProblem, ctrl, loss: float):
    """One run of the compiled loop from the onset's trim with ``ctrl``: the loss from the
    first sample, noise off, every state measured exactly (an open-loop command does not
    read the sensors; the stabilising replay does).  Returns (status, out, metrics)."""
    from hyperftc.faults.models import pack_faults
    from hyperftc.simulation import loop
    from hyperftc.simulation.simulate import SimOptions
    from hyperftc.simulation.streaming import finalize, new_accumulator

    pr = problem
    x0 = pr.trim0.state.copy()
    u0 = pr.u0.copy()
    faults = pack_faults([f"loss:elevator:{loss!r}@0"] if loss > 0 else [], pr.settings.judged,
                         pr.vehicle.params)
    cp, cs = ctrl.build(pr.vehicle, x0, u0, pr.dt, ())
    refs = np.ascontiguousarray(pr.refs_judged)
    out = loop.new_output(pr.N_judged + 1)
    phi_lim, de_lim = pr.conditions.actuators.limits(pr.vehicle.params)
    acc = new_accumulator(float(pr.criteria.settle), (*phi_lim, *de_lim),
                          rate_limit_dps=pr.conditions.elevator_rate_limit_dps, dt=pr.dt)
    status, rows = loop.run_closed_loop(type(ctrl).step, x0, u0, pr.vehicle.packed, pr.vehicle.packed,
                                        cp, cs, refs, faults, pr.act, noise=np.zeros((0, x0.size)),
                                        dt=pr.dt, n_sub=pr.n_sub,
                                        bounds=np.asarray(SimOptions().bounds()), out=out,
                                        delay=pr.conditions.delay_steps(pr.h), acc=acc)
    metrics = finalize(acc, loop.STATUS[int(status)][0], pr.dt, (math.nan, math.nan))
    return int(status), out[:int(rows)], metrics


#: The stabilising replay's LQR weights on the rigid states' deviations (V ft/s, h ft,
#: gamma, theta rad, Q rad/s) and on the inputs (phi, delta_e rad): a gentle loop
#: (crossover near 10 rad/s) that stays stable through the conditions' delay and actuators.
FEEDBACK_STATE_SCALES = (10.0, 50.0, math.radians(0.5), math.radians(0.5), math.radians(1.0))
FEEDBACK_INPUT_SCALES = (0.05, math.radians(2.0))


def feedback_gain(problem: RecoveryProblem, loss: float) -> np.ndarray:
    """The stabilising replay's gain (2, 11): LQR on the rigid states of the plant
    linearised at the faulted trim at the judged end (no feedback of the elastic states)."""
    import control

    lin = problem.vehicle.linearize(problem.trim_judged)
    nr = len(FEEDBACK_STATE_SCALES)
    A = lin.A[:nr, :nr]
    B = lin.B[:nr].copy()
    B[:, 1] *= problem.act[1, A_GAIN] * (1.0 - loss)
    Q = np.diag(1.0 / np.square(FEEDBACK_STATE_SCALES))
    R = np.diag(1.0 / np.square(FEEDBACK_INPUT_SCALES))
    K, _, _ = control.lqr(A, B, Q, R)
    out = np.zeros((2, lin.A.shape[0]))
    out[:, :nr] = np.asarray(K, float)
    return out


def replay(problem: RecoveryProblem, rec: Recovery) -> ReplayResult:
    """Fly a recovery through the compiled loop and judge it (docs/ceiling.md §4).

    1. The optimal commands with the feedback of :func:`feedback_gain` on the deviation
       from the optimal states (the round-off between the two arithmetics would otherwise
       grow along the unstable short period); the commands that run issued are logged.
    2. Those commands flown open loop, with no feedback: the same run to the bit, judged
       by the sweeps' criterion (:func:`~hyperftc.simulation.criteria.judge`) and the
       terminal tolerances.  ``max_correction_deg`` says how far the flown command is from
       the optimiser's; ``open_loop_departure_s`` when the optimiser's command alone, with
       no feedback at all, leaves the criterion's band.
    """
    from hyperftc.controllers.replay import Replay
    from hyperftc.simulation import loop
    from hyperftc.simulation.criteria import judge

    pr, n = problem, rec.loss
    tail_x, tail_u = pr.tail(n)
    plan = np.vstack([rec.states[:pr.N, :11], tail_x[:-1]])
    optimal = np.vstack([rec.commands, tail_u[:-1]])
    Nj = pr.N_judged
    st1, out1, _ = _loop_run(pr, Replay(optimal, plan, feedback_gain(pr, n)), n)
    us = loop.split_output(out1)[1]
    flown = np.column_stack([us[:Nj, loop.C_PHI_CMD], us[:Nj, loop.C_DE_CMD]])
    if flown.shape[0] < Nj or not np.all(np.isfinite(flown)):  # the stabilised run failed
        flown = np.vstack([flown[np.all(np.isfinite(flown), axis=1)], optimal])[:Nj]
    st2, out2, metrics = _loop_run(pr, Replay(flown), n)
    xs2, us2, _, _ = loop.split_output(out2)
    cls = judge(metrics, pr.criteria)
    terminal = st2 == 0 and xs2.shape[0] == Nj + 1 and _terminal_ok(pr, n, xs2[-1], us2[-1])
    # the optimiser's command alone (with the trims' after the transient), no feedback
    st3, out3, _ = _loop_run(pr, Replay(optimal), n)
    xs3 = loop.split_output(out3)[0]
    r3 = pr.refs_judged[:xs3.shape[0]]
    err = np.maximum(np.abs(xs3[:, 0] - r3[:, 0]) / pr.criteria.V_tol,
                     np.abs(xs3[:, 1] - r3[:, 2]) / pr.criteria.h_tol)
    away = np.nonzero(~(err <= 1.0))[0]
    depart = float(away[0] * pr.dt) if away.size else math.inf
    corr = float(np.degrees(np.max(np.abs(flown[:pr.N, 1] - rec.commands[:, 1]))))
    return ReplayResult(loop.STATUS[st2][0], loop.STATUS[st2][1], cls == "tolerated" and terminal,
                        cls, bool(terminal), float(metrics.get("max_abs_velocity_error", math.nan)),
                        float(metrics.get("max_abs_altitude_error", math.nan)), corr, depart)


def _terminal_ok(pr: RecoveryProblem, loss: float, x, u) -> bool:
    """The judged end within ``tail_tolerance`` x the transient's terminal tolerances of the
    faulted quasi-steady trim on the reference: flight can go on."""
    from hyperftc.scenarios.references import R
    from hyperftc.simulation import loop

    s, te, r = pr.settings, pr.trim_judged, pr.refs_judged[-1]
    gamma_ref = math.asin(max(-1.0, min(1.0, r[R.h_dot] / r[R.V])))
    de_end = te.delta_e / (pr.act[1, A_GAIN] * (1.0 - loss))
    f = s.tail_tolerance
    return bool(abs(x[2] - gamma_ref) <= f * math.radians(s.terminal_gamma_deg)
                and abs(x[3] - x[2] - te.alpha) <= f * math.radians(s.terminal_alpha_deg)
                and abs(x[4] - pr.gdot_judged) <= f * math.radians(s.terminal_Q_dps)
                and abs(u[loop.C_DE_POS] - de_end) <= f * math.radians(s.terminal_elevator_deg)
                and abs(u[loop.C_PHI_POS] - te.phi) <= f * s.terminal_phi)


@dataclasses.dataclass
class DynamicCeiling:
    """The answer of :func:`dynamic_ceiling` (``as_dict`` for JSON)."""

    dynamic_ceiling: float
    static_ceiling: float  # over the reference from the onset on
    static_ceiling_rest: float  # over the reference after the horizon (the cap)
    scenario: str
    conditions: str
    onset: float
    latency: float
    resolution: float
    replay: dict
    solves: list
    settings: dict
    best: Any = dataclasses.field(default=None, repr=False)  # the Recovery at the ceiling

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d.pop("best")
        return d


def _static(problem: RecoveryProblem, start: float, end: float | None = None) -> float:
    from hyperftc.analysis.ceiling import loss_ceiling

    lo, hi = problem.act[1, A_LO], problem.act[1, A_HI]
    gain = problem.act[1, A_GAIN]
    return loss_ceiling(problem.scenario, problem.vehicle, start=start, end=end,
                        delta_e_limits=(lo, hi), gain=gain)["ceiling"]


def dynamic_ceiling(scenario="cruise", conditions="realistic", onset: float = 50.0,
                    latency: float = 0.0, vehicle=None, criteria: Criteria = Criteria(),
                    settings: RecoverySettings = RecoverySettings(), resolution: float = 0.01,
                    progress: Callable[[str], None] | None = None) -> DynamicCeiling:
    """The largest loss on the ``resolution`` grid that the optimal recovery survives, its
    replay passing in the compiled loop (docs/ceiling.md).

    The search: one solve that maximises the loss locates it; the grid point below is
    solved and replayed, then the bisection goes on between the last loss that passed and
    the first that did not (0 and the static ceiling from the onset are its ends).
    """
    from hyperftc.conditions import as_conditions
    from hyperftc.errors import ConfigError
    from hyperftc.vehicle.model import Vehicle, require_flexible

    vehicle = Vehicle() if vehicle is None else vehicle
    require_flexible(vehicle, "the dynamic ceiling (its optimal-control transcription)")
    if not (isinstance(resolution, (int, float)) and 0 < resolution <= 0.5):
        raise ConfigError(f"resolution must be in (0, 0.5], got {resolution!r}")
    cond = as_conditions(conditions)
    say = progress or (lambda msg: None)
    pr = RecoveryProblem(vehicle, scenario, cond, onset, latency, criteria, settings)
    static = _static(pr, onset)
    rest_start = onset + settings.judged
    end = pr.scenario.default_duration
    rest = _static(pr, rest_start) if rest_start < end else 1.0
    top = math.floor(static / resolution + 1e-9)  # grid index of the highest candidate
    solves: list[dict] = []
    found: dict[int, tuple[Recovery, ReplayResult]] = {}

    def attempt(i: int, warm=None, upto=None):
        loss = round(i * resolution, 12)
        rec = pr.solve(loss, warm=warm, upto=None if upto is None else round(upto * resolution, 12))
        rep = replay(pr, rec) if rec.feasible else None
        ok = bool(rec.feasible and rep is not None and rep.passed)
        solves.append({"loss": rec.loss, "seek": upto is not None, "feasible": rec.feasible,
                       "solver_status": rec.solver_status, "iterations": rec.iterations,
                       "seconds": round(rec.seconds, 2),
                       "replay_passed": None if rep is None else rep.passed})
        say(f"loss {rec.loss:.4f}{' (sought)' if upto is not None else ''}: "
            f"{'recovered' if ok else 'not recovered'} ({rec.solver_status}, {rec.iterations} "
            f"iterations, {rec.seconds:.0f} s)")
        return rec, rep, ok

    good, bad, warm, probes = -1, top + 1, None, []
    if top >= 0:
        rec, _, _ = attempt(0, upto=top)  # the largest loss the optimiser reaches from 0
        if rec.feasible:
            warm = rec
            i0 = min(top, math.floor(rec.loss / resolution + 1e-9))
            probes = [i0, i0 + 1]
    while bad - good > 1:
        i = probes.pop(0) if probes else (good + bad) // 2
        if not good < i < bad:
            continue
        rec_i, rep_i, ok = attempt(i, warm=warm)
        if ok:
            good, warm = i, rec_i
            found[i] = (rec_i, rep_i)
        else:
            bad = i
    good = None if good < 0 else good
    value = 0.0 if good is None else round(min(good * resolution, rest), 12)
    best = found.get(good) if good is not None else None
    return DynamicCeiling(value, round(static, 6), round(rest, 6), pr.scenario.name, cond.name,
                          float(onset), float(latency), float(resolution),
                          best[1].as_dict() if best else {"status": "none", "passed": False},
                          solves, dataclasses.asdict(settings), best[0] if best else None)
