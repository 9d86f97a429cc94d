"""``hyperftc budget``: the identification budget (docs/control.md, Sec. 8).

How many sensor-noise realisations x fault onsets the known-loss oracle holds when it learns
the loss at once, 20 ms or 50 ms late, beside the controllers asked for, at losses near the
limit.
"""

from __future__ import annotations

from hyperftc.cli.common import finite_float, int_at_least, print_json


def register(sub) -> None:
    from hyperftc.experiments.budget import LOSSES

    p = sub.add_parser("budget", help="how fast a loss must be known to be held (identification budget)",
                       description="Fly the known-loss oracle (told the loss at the onset, 20 ms "
                                   "and 50 ms later) and the given controllers over noise seeds x "
                                   "fault onsets at each loss, and count the realisations held "
                                   "(docs/control.md, Sec. 8).")
    p.add_argument("--conditions", default="realistic",
                   help="conditions preset or TOML file (default realistic)")
    p.add_argument("--scenario", default="cruise", help="cruise or maneuver (default cruise)")
    p.add_argument("--controller", action="append", default=[],
                   help="a controller beside the oracle (repeatable; default: l1 with and without "
                        "its loss detector)")
    p.add_argument("--loss", default=",".join(f"{n:g}" for n in LOSSES),
                   help="the losses, a comma-separated list (default %(default)s)")
    p.add_argument("--seeds", type=int_at_least(1), default=2, help="noise seeds 1..N (default 2)")
    p.add_argument("--onsets", type=int_at_least(1), default=9,
                   help="fault onsets spread over 40-200 s (default 9)")
    p.add_argument("--after", type=finite_float, default=100.0,
                   help="s each run lasts after its onset (default 100)")
    p.add_argument("--workers", type=int_at_least(1), default=None, help="processes (default: all cores)")
    p.add_argument("--json", action="store_true", help="print the counts as JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    import numpy as np

    from hyperftc.cli.sweep import check_study
    from hyperftc.conditions import as_conditions
    from hyperftc.experiments.budget import ROWS, format_budget, identification_budget
    from hyperftc.experiments.sweep import loss_grid

    cond = as_conditions(args.conditions)
    losses = loss_grid(args.loss)
    rows = {k: v for k, v in ROWS.items() if k.startswith("oracle")}
    rows.update({c: c for c in args.controller} if args.controller else
                {k: v for k, v in ROWS.items() if not k.startswith("oracle")})
    onsets = tuple(float(t) for t in np.linspace(40.0, 200.0, args.onsets))
    check_study(args.scenario, list(rows.values()), args.loss, onsets[0], onsets[-1] + args.after,
                20.0, cond)
    share = identification_budget(rows, losses, args.scenario, cond, tuple(range(1, args.seeds + 1)),
                                  onsets, args.after, args.workers)
    if args.json:
        total = share.attrs["realisations"]
        print_json({"scenario": share.attrs["scenario"], "conditions": share.attrs["conditions"],
                    "realisations": total, "losses": list(losses),
                    "held": {r: [int(round(v * total)) for v in share.sel(row=r).values]
                             for r in share.row.values}})
        return 0
    print(format_budget(share))
    return 0
