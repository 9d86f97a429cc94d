"""The benchmark table: controllers compared under the same conditions, on the same cases.

Rows are controllers (by default the paper's PID, the tuned PID, INDI, MRAC, MRAC with a
closed-loop reference model, the paper's L1 design and the redesigned L1); columns, all
measured under one set of flight conditions:

* the largest tolerated elevator loss per scenario (the sweep, 0 to 0.6 in steps of 0.05,
  onset 50 s, then refined by bisection to 0.01, the dynamic ceiling's resolution, a loss
  counting only when held in each of three sensor-noise realisations;
  ``hyperftc.experiments.sweep``);
* the time-delay margin at no fault (the nonlinear closed loop, an added delay on both
  channels, ``hyperftc.analysis.margins``), the smaller over the two scenarios;
* the elevator rate rms and high-frequency fraction of a fault-free run, the larger over
  the two scenarios, and the nominal tracking errors;
* the success rate of a short Monte Carlo campaign with model uncertainty (+/-10 % on the
  aerodynamic coefficients, an elevator loss U[0, 0.5] at a random onset, the manoeuvre),
  with its Wilson interval.

Every controller flies exactly the same cases.  The tuned configurations were tuned on
other cases (``docs/tuning.md``: training losses 0.1..0.5 at other onsets), with the same
budget and cost, which the table carries.  The winner per scenario is the controller
with the largest tolerated loss, ties broken by the larger delay margin, then by the
lower elevator rate; the report states it in one sentence per scenario.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Sequence

import numpy as np

from hyperftc.errors import ConfigError

DEFAULT_CONTROLLERS = ("pid", "pid-tuned", "indi", "mrac", "mrac-crm", "l1-paper", "l1")
#: rows flown by a tuned configuration when one is shipped (docs/compare.md)
TUNED = {"indi": "indi-sync-tuned", "mrac": "mrac-tuned", "mrac-crm": "mrac-crm-tuned"}
SCENARIOS = ("cruise", "maneuver")
SCENARIO_TEXT = {"cruise": "level flight (8,000 ft/s, 80,000 ft)",
                 "maneuver": "the pitching manoeuvre (to 10,000 ft/s, 100,000 ft)"}
#: Runs of the Monte Carlo column: ``compare``'s default, the report's and the README's.
MC_RUNS = 20


@dataclasses.dataclass(frozen=True)
class CompareSettings:
    """What the table measures (defaults as in the module docstring)."""

    losses: str = "0:0.6:0.05"
    refine: float | None = 0.01  # each row's largest loss refined to this step (None: the grid's)
    replicates: int = 3  # noise realisations a refined loss must hold in
    onset: float = 50.0
    duration: float | None = None  # s, default each scenario's (500 s)
    delay_tol: float = 0.005  # s, resolution of the delay margin (the plant step)
    delay_max: float = 0.5  # s
    mc_runs: int = MC_RUNS
    mc_seed: int = 1
    mc_duration: float = 300.0  # s
    margins: bool = True
    monte_carlo: bool = True

    def __post_init__(self):
        if isinstance(self.mc_runs, bool) or not isinstance(self.mc_runs, int) \
                or not 0 <= self.mc_runs <= 100_000:
            raise ConfigError(f"mc_runs must be a whole number in [0, 100,000], got {self.mc_runs!r}")
        from hyperftc.experiments.sweep import check_refine

        object.__setattr__(self, "refine", check_refine(self.refine, self.replicates))


def _margin_settings(settings: CompareSettings):
    """The margin searches of the delay-margin column."""
    from hyperftc.analysis.margins import Settings

    return Settings(delay_tol=settings.delay_tol, delay_max=settings.delay_max, gain_channels=(),
                    delay_channels=("both",), linear=False, onset=settings.onset,
                    duration=settings.duration)


def planned_runs(settings: CompareSettings | None = None,
                 n_controllers: int = len(DEFAULT_CONTROLLERS)) -> int:
    """At most how many runs one table flies (the margins at their upper bound)."""
    from hyperftc.analysis.margins import count_runs
    from hyperftc.experiments.sweep import loss_grid

    st = CompareSettings() if settings is None else settings
    grid = loss_grid(st.losses)
    n = len(SCENARIOS) * n_controllers * (len(grid) + 1)  # sweeps, nominal runs
    if st.refine and len(grid) > 1:  # the bisections: probes x realisations
        step = max(b - a for a, b in zip(sorted(grid), sorted(grid)[1:]))
        probes = int(math.ceil(math.log2(max(2.0 * step / st.refine, 2.0))))
        n += len(SCENARIOS) * n_controllers * probes * st.replicates
    if st.margins:
        n += count_runs(len(SCENARIOS) * n_controllers, _margin_settings(st))
    return n + (n_controllers * st.mc_runs if st.monte_carlo else 0)


def _specs(names) -> dict:
    """Row name -> what flies it: the name, or ``{"name": tuned, "label": row}``."""
    from hyperftc.controllers.registry import available

    known = set(available())
    missing = [n for n in names if n not in known]
    if missing:
        raise ConfigError(f"unknown controller(s) {', '.join(missing)}; "
                          f"registered: {', '.join(sorted(known))}")
    return {n: ({"name": TUNED[n], "label": n} if TUNED.get(n) in known else n) for n in names}


def _nominal_runs(specs, conditions, settings, workers, store, base):
    from hyperftc.simulation.batch import derive, run_stored

    kw = {"conditions": conditions} if conditions is not None else {}
    keys = [(row, s) for row in specs for s in SCENARIOS]
    cases = [derive(base, scenario=s, controller=specs[row], faults=(), settling_time=0.0,
                  duration=settings.duration or 500.0, **kw) for row, s in keys]
    rows, _ = run_stored(cases, store, workers)
    out: dict = {row: {} for row in specs}
    for (row, s), m in zip(keys, rows):
        out[row][s] = m
    return out


def _monte_carlo(specs, conditions, settings, workers, base):
    """Success per controller on one shared set of uncertain plants and faults."""
    from hyperftc.experiments.campaign import wilson_interval
    from hyperftc.simulation.batch import derive, run_stored
    from hyperftc.simulation.criteria import Criteria, judge
    from hyperftc.vehicle.parameters import VehicleParameters

    rng = np.random.default_rng([settings.mc_seed, 11])
    crit = Criteria()
    hi = min(100.0, settings.mc_duration - crit.settle - 10.0)  # leave a judging window
    lo = min(30.0, 0.5 * hi)
    from hyperftc.simulation.batch import build_vehicles

    # the aerodynamic coefficients of the vehicle flown (the paper's: its eq. (2) fits)
    params = build_vehicles(base)[0].params
    names = params.names() if isinstance(params, VehicleParameters) else tuple(params.as_dict())
    aero = [n for n in names if n.startswith(("CL_", "CD_", "CM_"))]
    draws = []
    for _ in range(settings.mc_runs):
        scale = {n: float(1.0 + rng.uniform(-0.1, 0.1)) for n in aero}
        loss = float(rng.uniform(0.0, 0.5))
        onset = float(rng.uniform(lo, hi))
        draws.append((scale, loss, onset))
    kw = {"conditions": conditions} if conditions is not None else {}
    controllers = list(specs)
    cases = [derive(base, scenario="maneuver", controller=specs[c], vehicle_scale=scale,
                  faults=(f"loss:elevator:{loss:.6f}@{onset:.3f}",), duration=settings.mc_duration,
                  settling_time=onset + crit.settle, **kw)
             for c in controllers for scale, loss, onset in draws]
    rows, _ = run_stored(cases, None, workers)
    out = {}
    for i, c in enumerate(controllers):
        mine = rows[i * len(draws):(i + 1) * len(draws)]
        ok = sum(judge(m, crit) == "tolerated" for m in mine)
        out[c] = {"success_rate": ok / len(draws), "successes": ok, "runs": len(draws),
                  "interval": list(wilson_interval(ok, len(draws)))}
    return out


def _tuning_info(name):
    """Budget, seed, cost and conditions of a shipped tuned configuration (else None)."""
    from hyperftc.controllers.registry import configuration_document

    doc = configuration_document(name)
    t = (doc or {}).get("tuning")
    if not t:
        return None
    return {k: t[k] for k in ("budget", "seed", "cost", "conditions", "evaluations") if k in t}


def scenario_text(scenario: str, vehicle=None) -> str:
    """``SCENARIO_TEXT`` of a scenario as ``vehicle`` (default the paper's) flies it: its
    level-flight condition, or where its manoeuvre ends."""
    from hyperftc.scenarios.references import get_scenario

    scen = get_scenario(scenario, vehicle)
    ref = scen(np.array([0.0, scen.default_duration]))
    if scenario == "cruise":
        return f"level flight ({ref[0, 0]:,.0f} ft/s, {ref[0, 2]:,.0f} ft)"
    return f"the pitching manoeuvre (to {ref[-1, 0]:,.0f} ft/s, {ref[-1, 2]:,.0f} ft)"


def winner(rows: dict, scenario: str, cond_name: str, dynamic=None, ceiling=None,
           where: str | None = None) -> dict:
    """The scenario's winner (the ranking of :func:`_winner`) and its sentence: the leaders
    tied at the largest loss, the next, the ceilings, and how a tie was broken."""
    from hyperftc.reports.phrasing import names_text, ranking

    best = _winner(rows, scenario)[0][0]
    r = ranking({n: row["max_tolerated_loss"][scenario] for n, row in rows.items()},
                "tolerates the largest loss", "tie for the largest loss", nobody="tolerates a loss")
    text = f"In {where or SCENARIO_TEXT[scenario]} under {cond_name} conditions, {r['head']} ({r['values']}"
    if dynamic is not None:
        text += f"; dynamic ceiling {dynamic:.2f}"
    if ceiling is not None:
        text += f"; static ceiling {ceiling:.2f}"
    text += ")."
    if r["tied"]:
        text += f" Of {names_text(r['leaders'])}, {best} {_tie_break(rows, r['leaders'], best)}."
    return {"controller": best, "sentence": text, "tied": r["leaders"] if r["tied"] else [],
            "loss": r["best"], "next": r["next"], "runners_up": r["runners_up"], "margin": r["margin"]}


def _tie_break(rows: dict, leaders: list, best: str) -> str:
    """How ``best`` was chosen among ``leaders`` (the tie-breaks of :func:`_winner`)."""
    from hyperftc.reports.phrasing import ranking

    most = "larger" if len(leaders) == 2 else "largest"
    dm = ranking({n: rows[n].get("time_delay_margin_s") for n in leaders}, "", "", ".3f", unit=" s")
    if not dm["tied"] and dm["best"] is not None and best in dm["leaders"]:
        return f"has the {most} delay margin ({dm['values']})"
    rate = ranking({n: rows[n].get("elevator_rate_rms_dps") for n in leaders}, "", "", ".1f",
                   higher=False, unit=" deg/s rms")
    if not rate["tied"] and rate["best"] is not None and best in rate["leaders"]:
        return f"moves the elevator least ({rate['values']})"
    return "is listed first (equal on every tie-break)"


def _winner(rows: dict, scenario: str):
    def key(item):
        name, r = item
        n = r["max_tolerated_loss"][scenario]
        dm = r.get("time_delay_margin_s")
        rate = r.get("elevator_rate_rms_dps")
        return (-1.0 if n is None else n, -1.0 if dm is None else dm,
                -(rate if rate is not None and math.isfinite(rate) else 1e9))

    ranked = sorted(rows.items(), key=key, reverse=True)
    return ranked


def compare(conditions: Any = "ideal", controllers: Sequence[str] = DEFAULT_CONTROLLERS,
            settings: CompareSettings | None = None, workers: int | None = None,
            progress: bool = False, log=None, store=None, vehicle=None, base=None) -> dict:
    """Fly every controller on the same cases and return the benchmark table (a dict).

    ``vehicle`` (a packaged name, data file or :class:`~hyperftc.vehicle.Vehicle`; default
    the paper's) is the vehicle every run flies, or ``base`` a whole run description
    (:func:`~hyperftc.simulation.batch.study_base`)."""
    from hyperftc.progress import work
    from hyperftc.simulation.batch import default_workers, study_base
    from hyperftc.simulation.executor import shared_workers

    settings = CompareSettings() if settings is None else settings
    base = study_base(base, vehicle)
    name = _cond_name(conditions)
    planned = planned_runs(settings, len(dict.fromkeys(controllers)))
    with shared_workers(default_workers() if workers is None else workers), \
            work(f"benchmark table ({name})", planned, show=progress):
        return _compare(conditions, controllers, settings, workers, progress, log, store, base)


def _cond_name(conditions) -> str:
    return conditions if isinstance(conditions, str) else ("ideal" if conditions is None else "custom")


def _compare(conditions, controllers, settings, workers, progress, log, store, base) -> dict:
    from hyperftc.experiments.sweep import run_sweep
    from hyperftc.progress import work
    from hyperftc.simulation.batch import build_vehicles, vehicle_record

    controllers = list(dict.fromkeys(controllers))
    if not controllers:
        raise ConfigError("no controller to compare")
    specs = _specs(controllers)
    cond = None if conditions in (None, "ideal") else conditions
    cond_name = _cond_name(conditions)
    if log:
        log(f"compare ({cond_name}): {len(controllers)} controllers x 2 scenarios; sweeps, "
            f"nominal runs{', margins' if settings.margins else ''}"
            f"{', a ' + str(settings.mc_runs) + '-run campaign' if settings.monte_carlo else ''}")
    flown = list(specs.values())
    sweeps = {s: run_sweep(s, flown, settings.losses, settings.onset, settings.duration,
                           workers=workers, store=store, progress=progress, conditions=cond,
                           base=base, refine=settings.refine, replicates=settings.replicates)
              for s in SCENARIOS}
    with work("nominal runs"):
        nominal = _nominal_runs(specs, cond, settings, workers, store, base)
    delay = {}
    if settings.margins:
        from hyperftc.analysis.margins import margins

        res = margins(list(SCENARIOS), flown, losses=(0.0,), settings=_margin_settings(settings),
                      conditions=cond, workers=workers, progress=progress, base=base)
        for c in controllers:
            delay[c] = {s: res.entry(c, s, 0.0).get("time_delay_margin_s") for s in SCENARIOS}
    mc = {}
    if settings.monte_carlo:
        with work(f"Monte Carlo, {settings.mc_runs} runs"):
            mc = _monte_carlo(specs, cond, settings, workers, base)
    rows = {}
    for c in controllers:
        nm = nominal[c]
        rates = [nm[s].get("elevator_rate_rms_dps", math.nan) for s in SCENARIOS]
        r = {
            "max_tolerated_loss": {s: _largest(sweeps[s]["controllers"][c]) for s in SCENARIOS},
            "max_tolerated_loss_grid": {s: sweeps[s]["controllers"][c]["max_tolerated_loss"]
                                        for s in SCENARIOS},
            "elevator_rate_rms_dps": float(np.nanmax(rates)) if np.isfinite(rates).any() else None,
            "elevator_rate_rms_dps_by_scenario": dict(zip(SCENARIOS, rates)),
            "elevator_hf_fraction": max(nm[s].get("elevator_hf_fraction", 0.0) for s in SCENARIOS),
            "nominal": {s: {"status": nm[s].get("status"),
                            "max_abs_altitude_error": nm[s].get("max_abs_altitude_error"),
                            "max_abs_velocity_error": nm[s].get("max_abs_velocity_error")}
                        for s in SCENARIOS},
        }
        if c in delay:
            vals = [v for v in delay[c].values() if v is not None]
            r["time_delay_margin_s"] = min(vals) if len(vals) == len(SCENARIOS) else None
            r["time_delay_margin_s_by_scenario"] = delay[c]
        if c in mc:
            r["monte_carlo"] = mc[c]
        info = _tuning_info(specs[c]["name"] if isinstance(specs[c], dict) else c)
        if info:
            r["tuning"] = info
        rows[c] = r
    ceilings = {s: sweeps[s].get("ceiling") for s in SCENARIOS}
    record = vehicle_record(base)
    packaged = record["vehicle"] if isinstance(record["vehicle"], str) and not (
        record["vehicle_overrides"] or record["nominal_overrides"] or base.vehicle_scale) else None
    dynamic = dynamic_ceilings(cond, settings.onset, packaged)
    for r in rows.values():
        r["dynamic_ceiling"] = dynamic
        r["fraction_of_dynamic_ceiling"] = {
            s: (None if dynamic[s] is None or r["max_tolerated_loss"][s] is None or dynamic[s] <= 0
                else round(r["max_tolerated_loss"][s] / dynamic[s], 4)) for s in SCENARIOS}
    plant = build_vehicles(base)[0]
    winners = {s: winner(rows, s, cond_name, dynamic[s], ceilings[s], scenario_text(s, plant))
               for s in SCENARIOS}
    return {"conditions": cond_name, **record, "settings": dataclasses.asdict(settings),
            "refine": sweeps[SCENARIOS[0]].get("refine"), "ceilings": ceilings,
            "dynamic_ceilings": dynamic, "controllers": rows, "winner": winners}


def _largest(row: dict) -> float | None:
    """A sweep row's largest tolerated loss: the refined one where the sweep refined it."""
    return row.get("max_tolerated_loss_refined", row["max_tolerated_loss"])


def dynamic_ceilings(conditions, onset: float = 50.0, vehicle: str | None = "paper") -> dict:
    """The shipped dynamic ceiling of each scenario under exactly these conditions for the
    packaged ``vehicle`` (None where none is shipped, or for a vehicle that is not a packaged
    one as it is: ``hyperftc ceiling --dynamic`` computes it; docs/ceiling.md)."""
    from hyperftc.experiments.ceilings import lookup

    out = {}
    for s in SCENARIOS:
        e = None if vehicle is None else lookup(s, conditions, onset, vehicle=vehicle)
        out[s] = None if e is None else e["dynamic_ceiling"]
    return out
