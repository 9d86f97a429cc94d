"""``hyperftc compare``: the benchmark table of controllers under one set of conditions."""

from __future__ import annotations

from hyperftc.cli.common import add_vehicle_options, finite_float, int_at_least, print_json, vehicle_fields
from hyperftc.experiments.compare import MC_RUNS


def register(sub) -> None:
    p = sub.add_parser("compare", help="compare controllers on the same cases (benchmark table)",
                       description="Fly every controller on the same cases under the given "
                                   "conditions: largest tolerated loss per scenario (sweep), "
                                   "time-delay margin at no fault, elevator rate rms and nominal "
                                   "errors, and a short Monte Carlo campaign with model "
                                   "uncertainty; name the winner per scenario (docs/compare.md).")
    p.add_argument("--conditions", default="ideal", help="conditions preset or TOML file (default ideal)")
    p.add_argument("--controller", action="append", default=[],
                   help="a registered controller (repeatable; default pid, pid-tuned, indi, mrac, "
                        "l1-paper, l1)")
    p.add_argument("--mc-runs", type=int_at_least(0), default=MC_RUNS,
                   help=f"runs of the Monte Carlo column (0: skip it; default {MC_RUNS}, as in "
                        "the report)")
    p.add_argument("--no-margins", action="store_true", help="skip the time-delay margin column")
    p.add_argument("--refine", type=finite_float, default=0.01, metavar="STEP",
                   help="refine each row's largest tolerated loss to this step, held in every "
                        "noise realisation (default 0.01, the dynamic ceiling's resolution; 0: the "
                        "0.05 grid alone)")
    p.add_argument("--replicates", type=int_at_least(1), default=3,
                   help="noise realisations a refined loss must hold in (default 3)")
    p.add_argument("--workers", type=int_at_least(1), default=None, help="processes (default: all cores)")
    p.add_argument("--json", action="store_true", help="print the table as JSON")
    add_vehicle_options(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from hyperftc.experiments.compare import DEFAULT_CONTROLLERS, CompareSettings, compare
    from hyperftc.progress import say

    settings = CompareSettings(mc_runs=args.mc_runs, monte_carlo=args.mc_runs > 0,
                               margins=not args.no_margins, refine=args.refine,
                               replicates=args.replicates)
    from hyperftc.simulation.batch import Case

    base = Case(**vehicle_fields(args))
    _check(args, base)
    res = compare(args.conditions, args.controller or DEFAULT_CONTROLLERS, settings,
                  workers=args.workers, progress=True, log=say, base=base)
    if args.json:
        print_json(res)
        return 0
    print(format_table(res))
    return 0


def _check(args, base=None) -> None:
    """The conditions and controllers, checked before anything is printed or run."""
    from hyperftc.cli.sweep import check_study
    from hyperftc.conditions import as_conditions
    from hyperftc.experiments.compare import DEFAULT_CONTROLLERS

    cond = as_conditions(args.conditions)
    for scen in ("cruise", "maneuver"):
        check_study(scen, args.controller or DEFAULT_CONTROLLERS, "0", 50.0, None, 20.0, cond,
                    base=base)


def format_table(res: dict) -> str:
    def f(v, fmt):
        return "-" if v is None else format(v, fmt)

    dyn = res.get("dynamic_ceilings") or {}
    vehicle = res.get("vehicle", "paper")
    lines = [f"conditions: {res['conditions']}; vehicle: "
             f"{vehicle if isinstance(vehicle, str) else 'a parameter table'}"
             + (" with overrides" if res.get("vehicle_overrides") else ""),
             "dynamic ceiling: " + ", ".join(f"{s} {f(dyn.get(s), '.2f')}" for s in ("cruise", "maneuver"))
             + " (- : not computed for these conditions; hyperftc ceiling --dynamic)",
             _resolution_line(res.get("settings") or {}, res.get("refine")),
             f"{'controller':<12}{'cruise':>8}{'manoeuvre':>11}{'of ceiling':>12}{'delay s':>9}"
             f"{'rate dps':>10}{'MC success':>12}"]
    mc_runs = (res.get("settings") or {}).get("mc_runs")
    for name, r in res["controllers"].items():
        mc = r.get("monte_carlo")
        mc_text = f"{100 * mc['success_rate']:.0f} %" if mc else "-"
        fr = r.get("fraction_of_dynamic_ceiling") or {}
        frac = "/".join(f(None if fr.get(s) is None else 100 * fr[s], ".0f") for s in ("cruise", "maneuver"))
        lines.append(f"{name:<12}{f(r['max_tolerated_loss']['cruise'], '.2f'):>8}"
                     f"{f(r['max_tolerated_loss']['maneuver'], '.2f'):>11}"
                     f"{(frac + ' %' if frac != '-/-' else '-'):>12}"
                     f"{f(r.get('time_delay_margin_s'), '.3f'):>9}"
                     f"{f(r.get('elevator_rate_rms_dps'), '.1f'):>10}"
                     f"{mc_text:>12}")
    if any(r.get("monte_carlo") for r in res["controllers"].values()):
        lines.append(f"MC success: of {mc_runs} uncertain plants with a random loss (docs/compare.md)")
    lines += [w["sentence"] for w in res["winner"].values()]
    return "\n".join(lines)


def _resolution_line(settings: dict, refine: dict | None) -> str:
    if not settings.get("refine") or not refine:
        return "largest tolerated loss on the grid " + str(settings.get("losses", ""))
    n = refine["realisations"]
    return (f"largest tolerated loss at {refine['step']:g}, held in "
            + (f"each of {n} sensor-noise realisations (seeds " + ", ".join(map(str, refine["seeds"]))
               + ")" if n > 1 else "the one realisation (no sensor noise)"))
