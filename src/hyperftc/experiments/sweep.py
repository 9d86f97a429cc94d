"""Fault-tolerance sweeps: elevator loss from 0 to 1 (paper Sec. 4), classified per run.

Each run is classified, over the judging window that starts ``settle`` seconds
after the fault onset and lasts to the end of the run, as

* ``tolerated``: the run completes and |V_e| <= ``V_tol`` and |h_e| <= ``h_tol`` throughout;
* ``velocity-only``: it completes, velocity within ``V_tol`` but altitude not;
* ``over-rate``: it completes with velocity in its band, but under conditions with an
  elevator rate limit its commanded elevator rate breaks the rate rule
  (:func:`hyperftc.simulation.metrics.within_rate_limit`, thresholds in :class:`Criteria`);
* ``lost``: it diverges, or velocity leaves its band.

The largest tolerated loss is the largest n such that every loss on the grid up to n
is tolerated (the paper's "maximum fault rate the controller can tolerate"); the
largest loss tolerated anywhere on the grid is reported beside it.  With ``refine`` a
finer step, ``max_tolerated_loss_refined`` is the largest loss on that step, between one
grid step below the grid's answer and the next grid loss, that is tolerated in every one
of ``replicates`` noise realisations, found by bisection (docs/compare.md, "Resolution").
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Sequence

from hyperftc.controllers.registry import spec_name as _name
from hyperftc.errors import ConfigError, float_or_nan
from hyperftc.simulation.batch import Case, derive, run_stored, study_base, vehicle_record
from hyperftc.simulation.criteria import CLASSES, Criteria, case_conditions, classify, classify_signals, judge  # noqa: F401


def max_tolerated(losses: Sequence[float], classes: Sequence[str]) -> float | None:
    """The largest loss such that every loss on the grid up to it is tolerated."""
    best = None
    for n, c in sorted(zip(losses, classes)):
        if c != "tolerated":
            break
        best = float(n)
    return best


def loss_grid(spec: str | Sequence[float] = "0:1:0.05") -> list[float]:
    """Parse ``START:STOP:STEP`` (inclusive) or a list of values into a loss grid."""
    if isinstance(spec, str):
        parts = spec.split(":")
        try:
            if len(parts) == 3:
                a, b, s = (float(p) for p in parts)
                if s <= 0 or b < a:
                    raise ValueError
                n = int(math.floor((b - a) / s + 1e-9))
                vals = [round(a + i * s, 10) for i in range(n + 1)]
            else:
                vals = [float(p) for p in spec.split(",")]
        except ValueError:
            raise ConfigError(f"bad loss grid {spec!r}; use START:STOP:STEP (e.g. 0:1:0.05) "
                              "or a comma-separated list") from None
    else:
        vals = [float(v) for v in spec]
    if not vals:
        raise ConfigError("the loss grid is empty")
    for v in vals:
        if not (math.isfinite(v) and 0.0 <= v <= 1.0):
            raise ConfigError(f"loss {v:g} is outside [0, 1]")
    return vals


def sweep_cases(scenario: str, controllers: Sequence, losses: Sequence[float], onset: float,
                duration: float, criteria: Criteria, dt: float = 0.01, conditions=None,
                faults: Sequence[str] = (), base: Case | None = None) -> list[Case]:
    """The runs of a sweep; ``conditions`` as for :func:`case_conditions`, ``faults`` are
    extra faults (e.g. sensor faults) added to every run, ``base`` the run description
    they start from (:func:`~hyperftc.simulation.batch.study_base`: the vehicle)."""
    cond = case_conditions(conditions)
    base = study_base(base)
    cases = []
    for c in controllers:
        for n in losses:
            loss = (f"loss:elevator:{n:.6g}@{onset:g}",) if n > 0 else ()
            cases.append(derive(base, scenario=scenario, controller=c, faults=loss + tuple(faults),
                              duration=duration, dt=dt, settling_time=onset + criteria.settle,
                              conditions=cond, tag={"loss": float(n), "controller": _name(c)}))
    return cases


def run_sweep(scenario: str = "cruise", controllers: Sequence = ("pid", "l1"),
              losses: Sequence[float] | str = "0:1:0.05", onset: float = 50.0,
              duration: float | None = None, criteria: Criteria = Criteria(),
              workers: int | None = None, store=None, progress: bool = True, dt: float = 0.01,
              ceiling: bool = True, conditions=None, faults: Sequence[str] = (),
              vehicle=None, base: Case | None = None, refine: float | None = None,
              replicates: int = 3) -> dict:
    """Sweep elevator loss for each controller; returns per-loss classes and metrics.

    ``refine`` (e.g. 0.01): each controller's largest tolerated loss on that finer step,
    held in each of ``replicates`` noise realisations (``max_tolerated_loss_refined``,
    ``refined``; one realisation under conditions without noise).

    ``conditions`` are the flight conditions of every run (None = ``ideal``), ``faults``
    extra faults of every run beside the swept loss; ``vehicle`` (a packaged name, data
    file or :class:`~hyperftc.vehicle.Vehicle`; default the paper's) the vehicle flown, or
    ``base`` a whole run description to start from (its vehicle, overrides, model).

    ``store`` (a :class:`~hyperftc.experiments.store.RunStore`) keeps finished runs: runs
    already in it are not repeated, new ones are added as they finish.
    """
    from hyperftc.scenarios.references import get_scenario

    base = study_base(base, vehicle)
    scen = get_scenario(scenario)
    duration = scen.default_duration if duration is None else float(duration)
    if not 0 <= onset < duration:
        raise ConfigError(f"fault onset {onset:g} s must be within the run (0 to {duration:g} s)")
    losses = loss_grid(losses)
    refine = check_refine(refine, replicates)
    controllers = list(controllers)
    names = [_name(c) for c in controllers]
    if len(set(names)) != len(names):
        raise ConfigError("controllers in a sweep need distinct names")
    from hyperftc.faults.models import parse_faults

    extra = tuple(f.spec() for f in parse_faults(faults))
    cases = sweep_cases(scen.name, controllers, losses, onset, duration, criteria, dt, conditions,
                        extra, base)
    from hyperftc.progress import work

    with work(f"sweep {scen.name}", show=progress):
        results, reused = run_stored(cases, store, workers, progress,
                                     lambda c, r: {**r, "tag": dict(c.tag), "scenario": scen.name})
    out = {"scenario": scen.name, "losses": losses, "onset": onset, "duration": duration,
           "criteria": dataclasses.asdict(criteria), "controllers": {}, "reused": reused,
           "conditions": cases[0].conditions if cases else None, "faults": list(extra),
           **vehicle_record(base)}
    for k, name in enumerate(names):
        rows = results[k * len(losses):(k + 1) * len(losses)]
        cls = [judge(r, criteria) for r in rows]
        out["controllers"][name] = {
            "class": cls,
            "status": [r.get("status") for r in rows],
            "t_end": [_f(r.get("t_end")) for r in rows],
            "max_abs_velocity_error": [_f(r.get("max_abs_velocity_error")) for r in rows],
            "max_abs_altitude_error": [_f(r.get("max_abs_altitude_error")) for r in rows],
            "rms_altitude_error": [_f(r.get("rms_altitude_error")) for r in rows],
            "elevator_saturation_fraction": [_f(r.get("elevator_saturation_fraction")) for r in rows],
            "elevator_hf_fraction": [_f(r.get("elevator_hf_fraction")) for r in rows],
            "elevator_hf_rms_deg": [_f(r.get("elevator_hf_rms_deg")) for r in rows],
            "elevator_rate_rms_dps": [_f(r.get("elevator_rate_rms_dps")) for r in rows],
            "elevator_cmd_rate_rms_dps": [_f(r.get("elevator_cmd_rate_rms_dps")) for r in rows],
            "elevator_rate_excess_fraction": [_f(r.get("elevator_rate_excess_fraction")) for r in rows],
            "max_tolerated_loss": max_tolerated(losses, cls),
            "max_tolerated_anywhere": max((n for n, c in zip(losses, cls) if c == "tolerated"),
                                          default=None),
        }
    if refine:
        _refine(out, scen.name, controllers, names, losses, refine, replicates, onset, duration,
                criteria, dt, conditions, extra, base, store, workers, progress)
    if ceiling:
        from hyperftc.analysis.ceiling import loss_ceiling
        from hyperftc.simulation.batch import build_vehicles

        c = loss_ceiling(scen.name, build_vehicles(base)[0], duration=duration)
        out["ceiling"] = c["ceiling"]
        out["ceiling_detail"] = {k: v for k, v in c.items() if k != "trims"}
        for name in names:
            m = out["controllers"][name]["max_tolerated_loss"]
            out["controllers"][name]["gap_to_ceiling"] = None if m is None else c["ceiling"] - m
    return out


_f = float_or_nan


def check_refine(refine, replicates: int = 1) -> float | None:
    """``refine`` as a step in (0, 0.5], or None (0 and None: no refinement); ``replicates``
    a whole number of noise realisations in [1, 100]."""
    if isinstance(replicates, bool) or not isinstance(replicates, int) or not 1 <= replicates <= 100:
        raise ConfigError(f"replicates must be a whole number in [1, 100], got {replicates!r}")
    if refine is None:
        return None
    if isinstance(refine, bool) or not isinstance(refine, (int, float)) or not math.isfinite(refine) \
            or not 0.0 <= refine <= 0.5:
        raise ConfigError(f"the loss refinement step must be in (0, 0.5], got {refine!r}")
    return float(refine) if refine > 0 else None


def bracket(losses: Sequence[float], best: float | None, step: float) -> list[float]:
    """The fine lattice a refinement searches: from one grid step below ``best`` (the
    largest tolerated grid loss) at ``step`` up to, and ending on, the next grid loss above
    it; empty when nothing is tolerated.  When ``best`` is the grid's top the lattice ends
    at it."""
    if best is None:
        return []
    grid = sorted(float(n) for n in losses)
    below = [n for n in grid if n < best - 1e-12]
    above = [n for n in grid if n > best + 1e-12]
    lo = below[-1] if below else best
    hi = above[0] if above else best
    k = int(math.floor((hi - lo) / step + 1e-9))
    points = [round(lo + i * step, 10) for i in range(k + 1)]
    return points if abs(points[-1] - hi) < 1e-9 else points + [round(hi, 10)]


def _refine(out, scenario, controllers, names, losses, step, replicates, onset, duration,
            criteria, dt, conditions, extra, base, store, workers, progress):
    """Each controller's largest loss on the fine lattice held in every noise realisation,
    by a bisection between one grid step below its largest tolerated grid loss (taken as
    held) and the next grid loss (not held); every probe is flown in ``replicates``
    realisations, the first the grid's own (docs/compare.md, "Resolution")."""
    from hyperftc.conditions import as_conditions
    from hyperftc.progress import work

    cond = as_conditions(conditions)
    seed0 = int(cond.sensors.seed or 0)
    seeds = [None] + [seed0 + 1000 * k for k in range(1, replicates)] if cond.noise_sigmas() else [None]
    known = {}  # (controller, loss, realisation) -> tolerated
    for name in names:
        row = out["controllers"][name]
        for n, c in zip(losses, row["class"]):
            known[(name, round(float(n), 10), 0)] = c == "tolerated"
    state = {}
    for name in names:
        best = out["controllers"][name]["max_tolerated_loss"]
        lattice = bracket(losses, best, step)
        if not lattice:
            continue
        hi = len(lattice) - 1 if lattice[-1] > best + 1e-12 else len(lattice)  # len: above the top
        state[name] = {"lattice": lattice, "lo": 0, "hi": hi, "probes": []}
    spec = dict(zip(names, controllers))
    with work(f"sweep {scenario}: refining at {step:g}", show=progress):
        while True:
            probes = {name: (st["lo"] + st["hi"]) // 2 for name, st in state.items()
                      if st["hi"] - st["lo"] > 1}
            if not probes:
                break
            todo, keys = [], []
            for name, i in probes.items():
                n = state[name]["lattice"][i]
                for k, seed in enumerate(seeds):
                    if (name, n, k) in known:
                        continue
                    for case in sweep_cases(scenario, [spec[name]], [n], onset, duration, criteria,
                                            dt, conditions, extra, base):
                        todo.append(case if seed is None else dataclasses.replace(case, seed=seed))
                        keys.append((name, n, k))
            if todo:
                rows, reused = run_stored(todo, store, workers, progress,
                                          lambda c, r: {**r, "tag": dict(c.tag), "scenario": scenario})
                out["reused"] += reused
                for key, r in zip(keys, rows):
                    known[key] = judge(r, criteria) == "tolerated"
            for name, i in probes.items():
                st = state[name]
                n = st["lattice"][i]
                held = all(known[(name, n, k)] for k in range(len(seeds)))
                st["probes"].append({"loss": n, "held": held,
                                     "held_in": sum(known[(name, n, k)] for k in range(len(seeds)))})
                st["lo" if held else "hi"] = i
    for name in names:
        row = out["controllers"][name]
        st = state.get(name)
        row["max_tolerated_loss_refined"] = (row["max_tolerated_loss"] if st is None
                                             else st["lattice"][st["lo"]])
        row["refined"] = {"probes": [] if st is None else st["probes"]}
    out["refine"] = {"step": step, "realisations": len(seeds),
                     "seeds": [seed0 if s is None else s for s in seeds]}


def save_sweep(result: dict, folder: str | Path) -> Path:
    """Write ``sweep_<scenario>.json`` (atomic) and return its path."""
    import json

    from hyperftc.fileio import atomic_write_text, to_jsonable

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"sweep_{result['scenario']}.json"
    atomic_write_text(path, json.dumps(to_jsonable(result), indent=2))
    return path
