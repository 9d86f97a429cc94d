"""``hyperftc sweep``: elevator-loss fault-tolerance sweep per controller (paper Sec. 4)."""

from __future__ import annotations

from pathlib import Path

from hyperftc.cli.common import (
    UsageError,
    add_conditions_options,
    add_run_options,
    add_vehicle_options,
    check_run_count,
    conditions_from_args,
    finite_float,
    grid_size,
    int_at_least,
    output_path,
    print_json,
    vehicle_fields,
)


def register(sub) -> None:
    p = sub.add_parser("sweep", help="sweep elevator loss and classify each run",
                       description="Run each controller at each elevator loss (default 0 to 1 in "
                                   "steps of 0.05) and classify the runs as tolerated, "
                                   "velocity-only or lost; report the largest tolerated loss and "
                                   "the physical ceiling.")
    p.add_argument("--scenario", default="cruise", help="cruise or maneuver (default cruise)")
    p.add_argument("--controller", action="append", default=[],
                   help="a registered controller, e.g. pid, pid-tuned, indi, mrac, l1-paper, l1 "
                        "(repeatable; default pid and l1)")
    p.add_argument("--loss", default="0:1:0.05", help="START:STOP:STEP or a list a,b,c (default 0:1:0.05)")
    p.add_argument("--refine", type=finite_float, default=0.0, metavar="STEP",
                   help="refine each controller's largest tolerated loss to this step, e.g. 0.01, "
                        "held in every noise realisation (default 0: the grid alone)")
    p.add_argument("--replicates", type=int_at_least(1), default=3,
                   help="noise realisations a refined loss must hold in (default 3)")
    p.add_argument("--onset", type=finite_float, default=50.0, help="fault onset, s (default 50)")
    p.add_argument("--duration", type=finite_float, default=None, help="s (default 500)")
    p.add_argument("--settle", type=finite_float, default=20.0,
                   help="judge the run from this long after the onset, s (default 20)")
    p.add_argument("--velocity-tol", type=finite_float, default=10.0, help="ft/s (default 10)")
    p.add_argument("--altitude-tol", type=finite_float, default=50.0, help="ft (default 50)")
    p.add_argument("--rate-rms-ratio", type=finite_float, default=1.0,
                   help="rate rule: commanded elevator rate rms at most this x the conditions' rate "
                        "limit (default 1)")
    p.add_argument("--rate-excess-fraction", type=finite_float, default=0.05,
                   help="rate rule: at most this fraction of samples above the rate limit (default 0.05)")
    p.add_argument("--fault", action="append", default=[], metavar="SPEC",
                   help="extra fault in every run, e.g. a sensor fault bias:Q:0.002@100 (repeatable)")
    p.add_argument("--workers", type=int_at_least(1), default=None, help="processes (default: all cores)")
    p.add_argument("--out", metavar="DIR", help="keep runs and results here (reused when run again)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    add_vehicle_options(p)
    add_run_options(p)
    add_conditions_options(p)
    p.set_defaults(func=run)


def check_study(scenario: str, controllers, loss: str, onset: float, duration, settle: float,
                conditions=None, faults=(), dt: float = 0.01, n_sub: int = 1, base=None):
    """Validate a sweep's arguments before anything is printed or run (also used by
    ``reproduce``, ``margins``): the scenario, the controllers, the timing, the loss grid,
    and one run per controller as it will be flown (the conditions, their delays against
    the plant step ``dt``, the extra faults against the run, the vehicle and model of
    ``base``, a :class:`~hyperftc.simulation.batch.Case`); returns the scenario's name,
    the duration and the loss grid."""
    from hyperftc.experiments.sweep import loss_grid
    from hyperftc.scenarios.references import SCENARIOS, get_scenario
    from hyperftc.simulation.simulate import check_time, get_controller

    scen = get_scenario(scenario)
    if scen.name not in SCENARIOS:
        raise UsageError(f"sweeps fly the built-in scenarios ({', '.join(SCENARIOS)}), "
                         f"not {scenario!r}")
    duration = scen.default_duration if duration is None else duration
    check_time(duration)
    if not 0 <= onset < duration:
        raise UsageError(f"fault onset {onset:g} s must be within the run (0 to {duration:g} s)")
    if not 0 <= settle or onset + settle >= duration:
        raise UsageError(f"--settle {settle:g} s: runs are judged from onset + settle, which must "
                         f"lie in [{onset:g}, {duration:g}) s (the run)")
    from hyperftc.controllers.registry import spec_name

    # the configurations flown, by name: l1 and l1-paper (one class) are two, L1 and l1 one
    names = [get_controller(c, scen.name).configuration_name if isinstance(c, str) else spec_name(c)
             for c in controllers]
    if len(set(names)) != len(names):
        raise UsageError("each --controller may be given once")
    grid_size(loss)
    losses = loss_grid(loss)
    from hyperftc.simulation.batch import build_vehicles, study_base
    from hyperftc.simulation.simulate import SimOptions, check_run

    vehicle, nominal = build_vehicles(study_base(base))
    extra = list(faults or ())
    for c in controllers:  # every input of the runs, checked as the runs will use it
        check_run(scen.name, c, extra + [f"loss:elevator:{max(losses, default=0.0)!r}@{onset!r}"],
                  duration, dt, vehicle=vehicle, nominal=nominal, options=SimOptions(n_sub=n_sub),
                  conditions=conditions, settling_time=onset + settle)
    return scen.name, duration, losses


def run(args) -> int:
    from hyperftc.experiments.store import RunStore
    from hyperftc.experiments.sweep import Criteria, check_refine, run_sweep, save_sweep

    controllers = args.controller or ["pid", "l1"]
    criteria = Criteria(V_tol=args.velocity_tol, h_tol=args.altitude_tol, settle=args.settle,
                        rate_rms_ratio=args.rate_rms_ratio,
                        rate_excess_fraction=args.rate_excess_fraction)
    conditions = conditions_from_args(args)
    from hyperftc.simulation.batch import Case

    base = Case(**vehicle_fields(args))
    check_run_count(len(controllers) * grid_size(args.loss), args.max_runs, "sweep", None)
    check_refine(args.refine, args.replicates)
    name, duration, losses = check_study(args.scenario, controllers, args.loss, args.onset,
                                         args.duration, args.settle, conditions, args.fault,
                                         base=base)
    store = None
    if args.out is not None:
        out = output_path(args.out, "--out", "dir")
        if out.is_dir():  # files already there must be regular files
            for f in (f"fault_tolerance_{name}.png", f"sweep_{name}.json", "sweep_runs.jsonl"):
                output_path(str(out / f), "--out")
        store = RunStore(Path(args.out) / "sweep_runs.jsonl")
    check_run_count(len(controllers) * len(losses), args.max_runs, "sweep",
                    f" ({len(controllers)} controller(s) x {len(losses)} loss(es))")
    res = run_sweep(args.scenario, controllers, losses, args.onset,
                    duration, criteria, args.workers, store=store, progress=True,
                    conditions=conditions, faults=args.fault, base=base, refine=args.refine,
                    replicates=args.replicates)
    if args.out:
        path = save_sweep(res, args.out)
        plot = Path(args.out) / f"fault_tolerance_{res['scenario']}.png"
        from hyperftc.reports.figures import plot_fault_tolerance

        plot_fault_tolerance(res, plot, res.get("ceiling"))
    status = 0
    if args.strict and any(st != "ok" for c in res["controllers"].values() for st in c["status"]):
        status = 1
    if args.json:
        out = {"scenario": res["scenario"], "vehicle": res["vehicle"],
               "ceiling": res.get("ceiling"), "losses": res["losses"],
               "conditions": conditions.as_dict(), "criteria": res["criteria"], "controllers": {}}
        for name, c in res["controllers"].items():
            out["controllers"][name] = {
                "max_tolerated_loss": c["max_tolerated_loss"],
                **({"max_tolerated_loss_refined": c["max_tolerated_loss_refined"],
                    "refined": c["refined"]} if "refined" in c else {}),
                "gap_to_ceiling": c.get("gap_to_ceiling"),
                "runs": [{"loss": n, "class": c["class"][i], "status": c["status"][i],
                          "t_end": c["t_end"][i],
                          "max_abs_velocity_error": c["max_abs_velocity_error"][i],
                          "max_abs_altitude_error": c["max_abs_altitude_error"][i],
                          "elevator_rate_rms_dps": c["elevator_rate_rms_dps"][i],
                          "elevator_cmd_rate_rms_dps": c["elevator_cmd_rate_rms_dps"][i],
                          "elevator_rate_excess_fraction": c["elevator_rate_excess_fraction"][i],
                          "elevator_hf_rms_deg": c["elevator_hf_rms_deg"][i]}
                         for i, n in enumerate(res["losses"])]}
        print_json(out)
        return status
    names = list(res["controllers"])
    print(f"sweep {res['scenario']} ({conditions.name} conditions): physical ceiling "
          f"{res.get('ceiling', float('nan')):.3f}")
    print(f"{'loss':>6}" + "".join(f"{n:>16}" for n in names))
    for i, n in enumerate(res["losses"]):
        print(f"{n:>6.2f}" + "".join(f"{res['controllers'][c]['class'][i]:>16}" for c in names))
    from hyperftc.reports.phrasing import value_text

    for c in names:
        row = res["controllers"][c]
        fine = ""
        if "refined" in row:
            r = res["refine"]
            fine = (f"; at {r['step']:g}, held in all {r['realisations']} noise realisation(s): "
                    f"{value_text(row['max_tolerated_loss_refined'])}"
                    + (" (probes: " + ", ".join(f"{p['loss']:g} held in {p['held_in']}"
                                                for p in row["refined"]["probes"]) + ")"
                       if row["refined"]["probes"] else ""))
        print(f"largest tolerated loss, {c}: {value_text(row['max_tolerated_loss'])}{fine}")
    if args.out:
        print(f"written {path} and {plot}")
    return status
