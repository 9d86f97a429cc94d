"""Robustness margins of the closed loop: time delay and input gain (docs/margins.md).

Nonlinear margins are found by bisection in the full simulation: an input delay
(or an input gain on one channel) is added through the run's flight conditions
(:mod:`hyperftc.conditions`) until the run fails the sweeps' success criterion
(:class:`~hyperftc.experiments.sweep.Criteria`, class ``tolerated``, judged from the
fault onset plus the settling time).  Every bisection step of every controller,
scenario, loss and margin is one batch of :func:`hyperftc.simulation.run_cases`.

Linear margins come from the sampled loop linearised at operating points of the
same runs, in the same conditions (actuator dynamics, delays, sensors, model errors;
not the noise), and cut at the actuators (:mod:`hyperftc.analysis.loopbreak`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, Sequence

from hyperftc.analysis.bisection import Bracket, Found, bisect  # noqa: F401 - margins' search
from hyperftc.controllers.registry import spec_name as _name
from hyperftc.errors import ConfigError, float_or_nan
from hyperftc.faults.models import CHANNELS

#: Delay channels of the nonlinear delay margin: both at once, then each alone.
DELAY_CHANNELS = ("both", "phi", "elevator")
#: The test input of every nonlinear run: a 1 s pulse on each actuator at the fault onset
#: (0.5 deg of elevator, 0.01 of fuel ratio), so that a loop made unstable by a delay or a
#: gain leaves its trim even when no fault excites it (a run at trim would otherwise stay
#: there, unstable or not, up to round-off).
EXCITATION = (("elevator", 0.5), ("phi", 0.01))
EXCITATION_LENGTH = 1.0
#: Mid-manoeuvre operating point of the linear margins (the climb runs 100 .. 400 s).
MANEUVER_MID = 250.0


# ---------------------------------------------------------------------------------------
# the study


@dataclasses.dataclass(frozen=True)
class Settings:
    """Search bounds, tolerances and run settings of a margins study (docs/margins.md)."""

    delay_max: float = 1.0  # s, the delay bracket is [0, delay_max]
    delay_tol: float = 0.001  # s; the plant step is set to it (delays are whole plant steps)
    gain_max: float = 10.0  # the gain-up bracket is [1, gain_max]
    gain_min: float = 0.0  # the gain-down bracket is [gain_min, 1]
    gain_tol: float = 0.01
    onset: float = 50.0  # s, fault onset (as in the sweeps)
    duration: float | None = None  # s, default the scenario's
    dt: float = 0.01
    delay_channels: tuple[str, ...] = DELAY_CHANNELS
    gain_channels: tuple[str, ...] = CHANNELS
    excitation: bool = True  # the pulses of EXCITATION at the onset
    linear: bool = True
    nonlinear: bool = True

    def __post_init__(self):
        for name in ("delay_max", "delay_tol", "gain_max", "gain_tol", "dt"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ConfigError(f"{name} must be a positive number, got {v!r}")
        if not (isinstance(self.gain_min, (int, float)) and 0 <= self.gain_min < 1):
            raise ConfigError(f"gain_min must be in [0, 1), got {self.gain_min!r}")
        if self.gain_max <= 1:
            raise ConfigError(f"gain_max must exceed 1, got {self.gain_max:g}")
        if not (isinstance(self.onset, (int, float)) and math.isfinite(self.onset) and self.onset >= 0):
            raise ConfigError(f"onset must be a non-negative number of seconds, got {self.onset!r}")
        if self.delay_tol > self.delay_max:
            raise ConfigError("delay_tol must not exceed delay_max")
        ratio = self.dt / self.delay_tol
        if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            raise ConfigError(f"delay_tol {self.delay_tol:g} s must divide the sample time "
                              f"{self.dt:g} s (delays are whole plant steps dt / n_sub)")
        for c in self.delay_channels:
            if c not in DELAY_CHANNELS:
                raise ConfigError(f"unknown delay channel {c!r}; use {', '.join(DELAY_CHANNELS)}")
        for c in self.gain_channels:
            if c not in CHANNELS:
                raise ConfigError(f"unknown gain channel {c!r}; use {', '.join(CHANNELS)}")

    @property
    def n_sub(self) -> int:
        return int(round(self.dt / self.delay_tol))


@dataclasses.dataclass
class Margins:
    """Result of :func:`margins`: ``entries[controller][scenario][loss]`` is a dict with
    ``time_delay_margin_s`` (both channels), ``time_delay_margin_s_by_channel``,
    ``gain_margin_up`` / ``gain_margin_down`` (per channel), their linear counterparts
    ``linear_*``, ``disk_margin`` (per channel) and details (docs/margins.md)."""

    scenarios: list[str]
    controllers: list[str]
    losses: list[float]
    settings: Settings
    criteria: Any
    conditions: dict | None
    n_runs: int
    entries: dict
    vehicle: dict = dataclasses.field(default_factory=dict)  # the study's vehicle fields

    def entry(self, controller: str, scenario: str, loss: float) -> dict:
        return self.entries[controller][scenario][loss_key(loss)]

    def to_dict(self) -> dict:
        from hyperftc.fileio import to_jsonable

        s = dataclasses.asdict(self.settings)
        s["n_sub"] = self.settings.n_sub
        return to_jsonable({"scenarios": self.scenarios, "losses": self.losses,
                            "settings": s, "criteria": dataclasses.asdict(self.criteria),
                            "conditions": self.conditions, "runs": self.n_runs,
                            **self.vehicle, "controllers": self.entries})


def loss_key(loss: float) -> str:
    return f"{float(loss):g}"


def _problems(combos, settings: Settings):
    """(combo index, kind, channel, Bracket) for every nonlinear margin of every combo."""
    out = []
    for ci in range(len(combos)):
        for ch in settings.delay_channels:
            out.append((ci, "delay", ch, Bracket(0.0, settings.delay_max, settings.delay_tol)))
        for ch in settings.gain_channels:
            out.append((ci, "gain_up", ch, Bracket(1.0, settings.gain_max, settings.gain_tol)))
            out.append((ci, "gain_down", ch, Bracket(1.0, settings.gain_min, settings.gain_tol)))
    return out


def count_runs(n_combos: int, settings: Settings) -> int:
    """Upper bound on the nonlinear runs of a study: one nominal run per combination, the far
    end of every bracket and one run per bisection step."""
    if not settings.nonlinear:
        return 0
    probs = _problems(range(n_combos), settings)
    return n_combos + sum(1 + b.steps for _, _, _, b in probs)


def margins(scenarios: Sequence[str] | str = "cruise", controllers: Sequence = ("pid", "l1"),
            losses: Sequence[float] = (0.0, 0.3), criteria=None, settings: Settings | None = None,
            conditions=None, workers: int | None = None, progress: bool = False,
            log: Callable[[str], None] | None = None, linear_at: Sequence[float] | None = None,
            evaluate_runs: Callable | None = None, vehicle=None, base=None) -> Margins:
    """Time-delay and gain margins per controller, scenario and loss (docs/margins.md).

    ``criteria`` (default the sweeps' :class:`~hyperftc.experiments.sweep.Criteria`) judges
    each run; ``conditions`` (a :class:`~hyperftc.conditions.Conditions`, a preset name or a
    dict; default ideal) are the flight conditions the margins are added to.
    ``linear_at`` overrides the operating-point times of the linear margins (default: the
    start of the judging window, and mid-manoeuvre for ``maneuver``).  ``log`` receives
    one line announcing the number of runs before the first.  ``evaluate_runs`` replaces
    the batch runner (tests): it gets a list of :class:`~hyperftc.simulation.Case` and
    returns their results.  ``vehicle`` (a packaged name, data file or
    :class:`~hyperftc.vehicle.Vehicle`; default the paper's) is the vehicle flown, or
    ``base`` a whole run description (:func:`~hyperftc.simulation.batch.study_base`).
    """
    from hyperftc.scenarios.references import get_scenario
    from hyperftc.simulation.batch import study_base
    from hyperftc.simulation.criteria import Criteria
    from hyperftc.simulation.simulate import get_controller

    settings = Settings() if settings is None else settings
    criteria = Criteria() if criteria is None else criteria
    base = study_base(base, vehicle)
    if settings.linear and not _linearisable(base):
        if log is not None:
            log("margins: no linear margins for this vehicle (the sampled loop's linearisation "
                "is built on the flexible vehicle's layout); nonlinear margins only")
        settings = dataclasses.replace(settings, linear=False)
    scen_names = [scenarios] if isinstance(scenarios, str) else list(scenarios)
    if not scen_names:
        raise ConfigError("no scenario given")
    scens = [get_scenario(s) for s in scen_names]
    controllers = list(controllers)
    if not controllers:
        raise ConfigError("no controller given")
    names = [_name(c) for c in controllers]
    if len(set(names)) != len(names):
        raise ConfigError("controllers need distinct names")
    for c in controllers:
        for s in scens:
            get_controller(c, s.name)  # unknown names fail here, before any run
    losses = [float(n) for n in losses]
    if not losses:
        raise ConfigError("no loss given")
    for n in losses:
        if not (math.isfinite(n) and 0.0 <= n < 1.0):
            raise ConfigError(f"loss {n:g} is outside [0, 1)")
    judge_from = settings.onset + criteria.settle
    for s in scens:
        dur = s.default_duration if settings.duration is None else settings.duration
        if not judge_from < dur:
            raise ConfigError(f"the judging window (from onset + settle = {judge_from:g} s) is "
                              f"empty: {s.name} runs {dur:g} s")
    cond_dict = _conditions_dict(conditions)
    combos = [(c, n_, s.name, n) for c, n_ in zip(controllers, names) for s in scens for n in losses]
    n_runs = count_runs(len(combos), settings)
    times = {s.name: _linear_times(s, settings, criteria, linear_at) for s in scens}  # validated
    if log is not None:
        n_lin = sum(len(t) for t in times.values()) * len(controllers) * len(losses) \
            if settings.linear else 0
        log(f"margins: {len(combos)} controller/scenario/loss combinations, at most {n_runs} "
            f"nonlinear runs, {n_lin} linearisations")
    entries: dict = {n_: {s.name: {} for s in scens} for n_ in names}
    for _c, n_, s, n in combos:
        entries[n_][s][loss_key(n)] = {"controller": n_, "scenario": s, "loss": n}
    done_runs = 0
    if settings.nonlinear:
        from hyperftc.progress import work

        with work("margins", n_runs, show=progress):
            done_runs = _nonlinear(combos, settings, criteria, cond_dict, entries, workers,
                                   progress, evaluate_runs, base)
    if settings.linear:
        jobs = [(c, s, n, settings, times[s], cond_dict, base) for c, _, s, n in combos]
        for (_, n_, s, n), lin in zip(combos, _linear_all(jobs, workers)):
            entries[n_][s][loss_key(n)].update(lin)
    from hyperftc.simulation.batch import vehicle_record

    return Margins(scen_names, names, losses, settings, criteria, cond_dict, done_runs, entries,
                   vehicle_record(base))


def _linearisable(base) -> bool:
    """Whether the linear margins can be taken on ``base``'s vehicle (the flexible one)."""
    from hyperftc.simulation.batch import build_vehicles
    from hyperftc.vehicle.model import Vehicle

    return isinstance(build_vehicles(base)[0], Vehicle)


def _conditions_dict(conditions) -> dict:
    """The base conditions as a plain dict (default: ideal)."""
    from hyperftc.conditions import as_conditions

    return as_conditions(conditions).as_dict()


def _case_conditions(cond_dict, kind: str, channel: str, value: float):
    """The :class:`~hyperftc.simulation.Case` conditions of one run: the base conditions
    with the delay added or the input gain multiplied (None when that is ideal, as the
    sweeps do)."""
    from hyperftc.conditions import Conditions
    from hyperftc.simulation.criteria import case_conditions

    c = Conditions.from_dict(cond_dict)
    if kind == "delay" and value != 0.0:
        c = c.with_delay(value, channel=channel)
    elif kind != "delay" and value != 1.0:
        c = c.with_input_gain(value, channel=channel)
    return case_conditions(c)


def _nonlinear(combos, settings, criteria, cond_dict, entries, workers, progress, evaluate_runs,
               base) -> int:
    from hyperftc.simulation.batch import derive, run_cases
    from hyperftc.simulation.criteria import judge

    probs = _problems(combos, settings)
    cache: dict[str, bool] = {}
    counter = [0]

    def case(ci, kind, ch, value):
        c, n_, s, n = combos[ci]
        cond = _case_conditions(cond_dict, kind, ch, value)
        faults = _faults(n, settings)
        return derive(base, scenario=s, controller=c, faults=faults, duration=_duration(s, settings),
                    dt=settings.dt, options={"n_sub": settings.n_sub},
                    settling_time=settings.onset + criteria.settle, conditions=cond,
                    tag={"controller": n_, "loss": n, "margin": kind, "channel": ch, "value": value})

    def evaluate(values, indices):
        cases = [case(probs[i][0], probs[i][1], probs[i][2], v) for v, i in zip(values, indices)]
        keys = [c.key() for c in cases]
        todo = {}
        for k, c in zip(keys, cases):
            if k not in cache and k not in todo:
                todo[k] = c
        if todo:
            batch = list(todo.values())
            runner = evaluate_runs or (lambda cs: run_cases(cs, workers=workers,
                                                            progress="margins" if progress else False))
            for k, r in zip(todo, runner(batch)):
                cache[k] = judge(r, criteria) == "tolerated"
            counter[0] += len(batch)
        return [cache[k] for k in keys]

    found = bisect([p[3] for p in probs], evaluate)
    for (ci, kind, ch, _), f in zip(probs, found):
        _, n_, s, n = combos[ci]
        e = entries[n_][s][loss_key(n)]
        e.setdefault("search", {})[f"{kind}.{ch}"] = dataclasses.asdict(f)
        if kind == "delay":
            if ch == "both":
                e["time_delay_margin_s"] = f.value
            else:
                e.setdefault("time_delay_margin_s_by_channel", {})[ch] = f.value
        else:
            e.setdefault(f"gain_margin_{kind[5:]}", {})[ch] = f.value
        e["nominal_tolerated"] = f.status != "nominal_fails"
    return counter[0]


def _faults(loss: float, settings: Settings) -> tuple[str, ...]:
    """The loss fault at the onset and, unless disabled, the excitation pulses."""
    on = settings.onset
    out = (f"loss:elevator:{loss:.6g}@{on:g}",) if loss > 0 else ()
    if settings.excitation:
        out += tuple(f"bias:{ch}:{v:g}@{on:g}-{on + EXCITATION_LENGTH:g}" for ch, v in EXCITATION)
    return out


def _duration(scenario: str, settings: Settings) -> float:
    from hyperftc.scenarios.references import get_scenario

    return get_scenario(scenario).default_duration if settings.duration is None else settings.duration


def _linear_times(scen, settings: Settings, criteria, linear_at) -> list[float]:
    dur = _duration(scen.name, settings)
    if linear_at is not None:
        times = [float(t) for t in linear_at]
    else:
        times = [settings.onset + criteria.settle]
        if scen.name == "maneuver" and MANEUVER_MID <= dur:  # a short run has no mid-manoeuvre
            times.append(MANEUVER_MID)
    for t in times:
        if not (math.isfinite(t) and 0 <= t <= dur):
            raise ConfigError(f"linearisation time {t:g} s is outside the run (0 to {dur:g} s)")
    return [round(t / settings.dt) * settings.dt for t in times]


def _linear_all(jobs: list, workers: int | None) -> list[dict]:
    """:func:`_linear` of each job, on ``workers`` processes (one job each at a time; the
    same numbers as in this process, whose BLAS is made single-threaded as the workers')."""
    from hyperftc.simulation.batch import default_workers
    from hyperftc.simulation.executor import run_pool, single_threaded_blas

    workers = min(default_workers() if workers is None else int(workers), len(jobs))
    if workers <= 1:
        with single_threaded_blas():
            return [_linear(*job) for job in jobs]
    out: list = [None] * len(jobs)

    def done(i, r):
        out[i] = r

    run_pool(_linear_job, enumerate(jobs), workers, done)
    return out


def _linear_job(job: tuple) -> dict:
    return _linear(*job)


def _linear(controller, scenario: str, loss: float, settings: Settings, times,
            conditions=None, base=None) -> dict:
    """The linear margins at each operating point, and the worst over the points.

    The loop is linearised in the study's conditions; with a delay or actuator dynamics
    at the runs' plant step (the actuator moves within a sample), else at n_sub = 1 (the
    plant sees the command held over the sample; the plant step only sets RK4's error)."""
    from hyperftc.analysis.loopbreak import has_actuator_states, linear_margins
    from hyperftc.simulation.batch import build_vehicles, study_base

    vehicle, nominal = build_vehicles(study_base(base))
    faults = (f"loss:elevator:{loss:.6g}@{settings.onset:g}",) if loss > 0 else ()
    n_sub = settings.n_sub if has_actuator_states(conditions) else 1
    points, errors = [], []
    for t in times:
        try:
            points.append(linear_margins(controller, scenario, faults, t, settings.dt, n_sub,
                                         vehicle, conditions=conditions, nominal=nominal))
        except ConfigError as exc:  # no operating point there (diverged, a limit active)
            errors.append(f"t = {t:g} s: {exc}")
    if not points:
        return {"linear_points": [], "linear_errors": errors, "linear_stable": None,
                "linear_time_delay_margin_s": None}
    out: dict = {"linear_points": points, "linear_errors": errors,
                 "linear_stable": all(p["spectral_radius"] < 1.0 for p in points),
                 "linear_time_delay_margin_s": min(p["time_delay_margin_s"] for p in points)}
    by = {}
    up, down, disk, interval, dpm, pm, wc = {}, {}, {}, {}, {}, {}, {}
    for ch in CHANNELS:
        act = [p["channels"][ch]["actuator"] for p in points]
        plant = [p["channels"][ch]["plant"] for p in points]
        by[ch] = min(a["time_delay_margin_s"] for a in act)
        up[ch] = min(a["gain_margin_up"] for a in plant)
        down[ch] = max(a["gain_margin_down"] for a in plant)
        worst = min(act, key=lambda a: a["disk_margin"])
        disk[ch] = worst["disk_margin"]
        interval[ch] = worst["disk_gain_interval"]
        dpm[ch] = worst["disk_phase_margin_deg"]
        tight = min(act, key=lambda a: a["time_delay_margin_s"])
        pm[ch] = tight["phase_margin_deg"]
        wc[ch] = tight["crossover_rad_s"]
    out.update({"linear_time_delay_margin_s_by_channel": by, "linear_gain_margin_up": up,
                "linear_gain_margin_down": down, "disk_margin": disk, "disk_gain_interval": interval,
                "disk_phase_margin_deg": dpm, "phase_margin_deg": pm, "crossover_rad_s": wc})
    return out


_f = float_or_nan
