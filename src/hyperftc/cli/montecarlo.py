"""``hyperftc montecarlo``: robustness campaigns (uncertain plants, random faults, both controllers).

    hyperftc montecarlo CONFIG.toml --out DIR [--runs N] [--seed S] [--workers W]
                        [--chunk-size C] [--scheduler tcp://HOST:8786] [--json]
    hyperftc montecarlo --resume DIR [--workers W] [--scheduler ADDR] [--json]

CONFIG is a campaign TOML file or the name of a packaged one (``quick``, ``robustness``,
``boundary``; a campaign of kind ``boundary`` bisects the largest tolerated loss per draw);
every ``[campaign]`` key, uncertainty entries, faults, noise and criteria can also be
given (or overridden) as options.  See docs/campaigns.md.
"""

from __future__ import annotations

import re
from pathlib import Path

from hyperftc.cli.common import (
    UsageError,
    finite_float,
    int_at_least,
    output_path,
    parse_assignments,
    preset_names,
    print_json,
)

_positive_int = int_at_least(1)
_non_negative_int = int_at_least(0)


def register(sub) -> None:
    p = sub.add_parser(
        "montecarlo", help="robustness campaign: random plants and faults, every controller",
        description="Monte Carlo campaign: each run draws relative parameter errors, an actuator "
                    "fault and noise from the campaign's distributions and is flown by every "
                    "controller. Results are stored chunk by chunk in --out (resumable), then "
                    "summarised (success rate with Wilson 95% interval, distributions, "
                    "sensitivity, worst runs) in summary.json and report.html.")
    p.add_argument("config", nargs="?", metavar="CONFIG.toml",
                   help="campaign file, or a packaged campaign name (quick, robustness, boundary)")
    p.add_argument("--out", metavar="DIR", help="campaign folder (created; re-running the same "
                   "campaign into it continues where it stopped; a boundary campaign defaults "
                   "to results/NAME-HASH)")
    p.add_argument("--resume", metavar="DIR", help="continue the campaign stored in DIR")
    g = p.add_argument_group("campaign (override the file's [campaign] keys)")
    g.add_argument("--name")
    g.add_argument("--scenario", help="cruise or maneuver")
    g.add_argument("--controllers", metavar="LIST", help="comma-separated, e.g. pid,l1")
    g.add_argument("--runs", type=_positive_int)
    g.add_argument("--seed", type=_non_negative_int)
    g.add_argument("--duration", type=finite_float, help="s")
    g.add_argument("--dt", type=finite_float, help="s")
    g.add_argument("--settling-time", type=finite_float, help="errors are judged after this time (s)")
    g.add_argument("--uncertainty", action="append", default=[], metavar="NAMES=DIST",
                   help="relative uncertainty, e.g. 'CL_*,CD_*=uniform:-0.2:0.2', "
                        "'CL_alpha=normal:0.05[:LOW:HIGH]', 'mass=-0.05..0.05:common' (repeatable)")
    g.add_argument("--fault", action="append", default=[], metavar="SPEC",
                   help="random fault KIND:CHANNEL[:VALUE][@ONSET[-END]] where each number may be "
                        "a range LO..HI (uniform), e.g. loss:elevator:0..0.5@50..350 (repeatable; "
                        "replaces the file's faults)")
    g.add_argument("--fault-probability", type=finite_float, metavar="P",
                   help="probability that a run has the fault(s)")
    g.add_argument("--noise", action="append", default=[], metavar="STATE=SIGMA",
                   help="measurement noise standard deviation (repeatable)")
    g.add_argument("--conditions", metavar="NAME|FILE",
                   help=f"flight conditions of every run: a preset ({preset_names()}) or a TOML file "
                        "(replaces the file's [conditions]; docs/conditions.md)")
    g.add_argument("--condition", action="append", default=[], metavar="KEY=VALUE",
                   help="override one condition setting, e.g. delay.elevator=0.03 (repeatable)")
    g.add_argument("--max-velocity-error", type=finite_float, metavar="FT_S",
                   help="success threshold on max |V_e| (default 10 ft/s)")
    g.add_argument("--max-altitude-error", type=finite_float, metavar="FT",
                   help="success threshold on max |h_e| (default 50 ft)")
    g.add_argument("--vehicle", metavar="NAME|TOML", help="the vehicle flown: a packaged vehicle "
                   "(paper, parker2007) or a parameter file (replaces the file's [vehicle])")
    g.add_argument("--set", metavar="NAME=VALUE", action="append", default=[],
                   help="override one parameter of the campaign's vehicle (plant and the "
                        "controllers' model; the uncertainty is drawn around it; repeatable)")
    e = p.add_argument_group("execution")
    e.add_argument("--workers", type=_positive_int, help="local processes (default: all cores; "
                   "1 = in this process)")
    e.add_argument("--chunk-size", type=_positive_int, metavar="C",
                   help="runs per stored chunk (each run flown by every controller)")
    e.add_argument("--scheduler", metavar="ADDR", help="Dask scheduler, e.g. tcp://HOST:8786")
    e.add_argument("--no-report", action="store_true", help="skip figures and report.html")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


_DEFINITION = ("vehicle", "set", "name", "scenario", "controllers", "runs", "seed", "duration", "dt",
               "settling_time",
               "uncertainty", "fault", "fault_probability", "noise", "conditions", "condition")


def _number(text: str, what: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise UsageError(f"{what}: {text!r} is not a number") from None


def _value_or_range(text: str, what: str):
    text = text.strip()
    if ".." in text:
        lo, _, hi = text.partition("..")
        return {"dist": "uniform", "low": _number(lo, what), "high": _number(hi, what)}
    return _number(text, what)


def parse_uncertainty_option(item: str) -> tuple[str, dict]:
    """``NAMES=DIST`` of ``--uncertainty`` as a ``[uncertainty]`` entry."""
    names, sep, spec = item.partition("=")
    names = names.strip()
    if not sep or not names or not spec.strip():
        raise UsageError(f"--uncertainty expects NAMES=DIST, got {item!r}")
    parts = [s.strip() for s in spec.split(":")]
    common = False
    if parts and parts[-1].lower() == "common":
        common = True
        parts = parts[:-1]
    what = f"--uncertainty {names}"
    if len(parts) == 1 and ".." in parts[0]:
        entry = _value_or_range(parts[0], what)
    elif parts and parts[0].lower() in ("uniform", "normal", "triangular", "fixed"):
        dist, nums = parts[0].lower(), [_number(x, what) for x in parts[1:]]
        layouts = {"uniform": [("low", "high")], "normal": [("sigma",), ("sigma", "low", "high")],
                   "triangular": [("low", "mode", "high")], "fixed": [("value",)]}
        keys = next((k for k in layouts[dist] if len(k) == len(nums)), None)
        if keys is None:
            raise UsageError(f"{what}: {dist} takes " + " or ".join(
                ":".join(k).upper() for k in layouts[dist]) + f", got {len(nums)} number(s)")
        entry = {"dist": dist, **dict(zip(keys, nums))}
    else:
        raise UsageError(f"{what}: expected uniform:LOW:HIGH, normal:SIGMA[:LOW:HIGH], "
                         f"triangular:LOW:MODE:HIGH, fixed:VALUE or LOW..HIGH, got {spec!r}")
    if not isinstance(entry, dict):
        entry = {"dist": "fixed", "value": entry}
    entry["params"] = [n.strip() for n in names.split(",") if n.strip()]
    if common:
        entry["common"] = True
    return names, entry


_FAULT = re.compile(r"^\s*(?P<head>[^@]+?)\s*(?:@\s*(?P<onset>(?:[^-]|(?<=[eE])-)+)\s*"
                    r"(?:-\s*(?P<end>.+?))?)?\s*$")


def parse_fault_option(item: str) -> dict:
    """``KIND:CHANNEL[:VALUE][@ONSET[-END]]`` with ranges ``LO..HI`` as a ``[fault]`` table."""
    m = _FAULT.match(item)
    head = m.group("head").split(":") if m else []
    if not m or not 2 <= len(head) <= 3:
        raise UsageError(f"--fault expects KIND:CHANNEL[:VALUE][@ONSET[-END]] (numbers or LO..HI), "
                         f"got {item!r}")
    out: dict = {"kind": head[0].strip(), "channel": head[1].strip()}
    what = f"--fault {item}"
    if len(head) == 3 and head[2].strip().lower() != "hold":
        out["value"] = _value_or_range(head[2], what)
    if m.group("onset"):
        out["onset"] = _value_or_range(m.group("onset"), what)
    if m.group("end"):
        out["end"] = _value_or_range(m.group("end"), what)
    return out


def build_document(args) -> tuple[dict, str | None]:
    """The campaign document from CONFIG (if any) and the options."""
    from hyperftc.experiments.campaign import read_document, resolve_campaign_path

    source = None
    doc: dict = {}
    if args.config:
        path = resolve_campaign_path(args.config)
        source = str(path)
        doc = read_document(path)
    c = doc.setdefault("campaign", {})
    if not isinstance(c, dict):
        return doc, source  # reported by the validator
    for key in ("name", "scenario", "runs", "seed", "duration", "dt", "settling_time", "chunk_size"):
        v = getattr(args, key)
        if v is not None:
            c[key] = v
    if args.controllers is not None:
        c["controllers"] = [s.strip() for s in args.controllers.split(",") if s.strip()]
    if args.uncertainty:
        unc = doc.setdefault("uncertainty", {})
        for item in args.uncertainty:
            label, entry = parse_uncertainty_option(item)
            if isinstance(unc, dict):
                unc[label] = entry
    if args.fault:
        doc["fault"] = [parse_fault_option(f) for f in args.fault]
    if args.fault_probability is not None:
        faults = doc.get("fault")
        if not faults:
            raise UsageError("--fault-probability needs a fault (--fault or [fault] in the file)")
        for f in [faults] if isinstance(faults, dict) else faults:
            if isinstance(f, dict):
                f["probability"] = args.fault_probability
    if args.noise:
        noise = doc.setdefault("noise", {})
        if isinstance(noise, dict):
            noise.update(parse_assignments(args.noise, "--noise"))
    if args.conditions or args.condition:
        from hyperftc.conditions import as_conditions, parse_override

        over = dict(parse_override(i) for i in args.condition)
        section = doc.get("conditions")
        if args.conditions or not isinstance(section, dict) or not section:
            section = {"preset": args.conditions or "ideal", "overrides": over}
        elif "preset" in section:  # the file's preset, its overrides and these
            section = {**section, "overrides": {**dict(section.get("overrides") or {}), **over}}
        else:  # a full conditions table in the file
            section = as_conditions(section).replace(**over).as_dict()
        doc["conditions"] = section
    if args.vehicle is not None or args.set:
        section = doc.get("vehicle")
        section = dict(section) if isinstance(section, dict) else {}
        if args.vehicle is not None:
            if not args.vehicle.strip():
                raise UsageError("--vehicle: the name is empty")
            from hyperftc.vehicle.model import vehicle_names, vehicle_spec

            named = args.vehicle in vehicle_names() or vehicle_spec_name(args.vehicle, vehicle_spec)
            key = "name" if named else "file"
            section = {key: args.vehicle if key == "name" else str(Path(args.vehicle).resolve()),
                       **({"set": section["set"]} if "set" in section else {})}
        if args.set:
            section["set"] = {**dict(section.get("set") or {}), **parse_assignments(args.set, "--set")}
        doc["vehicle"] = section
    _criteria(doc, args)
    return doc, source


def vehicle_spec_name(text: str, vehicle_spec) -> bool:
    """Whether ``text`` names a packaged vehicle in another spelling (``winged-cone``)."""
    from hyperftc.vehicle.model import vehicle_names

    if Path(text).suffix:
        return False
    try:
        return vehicle_spec(text) in vehicle_names()
    except Exception:  # noqa: BLE001 - not a name: a file (checked where it is read)
        return False


def _criteria(doc: dict, args) -> None:
    for key in ("max_velocity_error", "max_altitude_error"):
        v = getattr(args, key)
        if v is not None:
            crit = doc.setdefault("criteria", {})
            if isinstance(crit, dict):
                crit[key] = v


def format_summary(s: dict) -> str:
    crit = s["criteria"]
    lines = [f"campaign {s['name']}: {s['runs_done']}/{s['runs']} runs x {len(s['controller_names'])} "
             f"controllers, {s['scenario']} {s['duration']:g} s"
             + ("" if s.get("complete") else "   (INCOMPLETE: continue with --resume)"),
             f"success = completed, max |V_e| <= {crit['max_velocity_error']:g} ft/s and max |h_e| <= "
             f"{crit['max_altitude_error']:g} ft after {s['settling_time']:g} s", "",
             f"  {'controller':<12}{'success':>10}{'rate':>9}   {'95% CI (Wilson)':<18}"
             f"{'ok':>6}{'diverged':>10}{'error':>7}"]
    for name, c in s["controllers"].items():
        sc = c["status_counts"]
        lines.append(f"  {name:<12}{c['successes']:>5}/{c['n']:<4}{100 * c['success_rate']:>8.1f}%   "
                     f"[{100 * c['ci_low']:5.1f}, {100 * c['ci_high']:5.1f}] %   "
                     f"{sc.get('ok', 0):>4}{sc.get('diverged', 0):>10}{sc.get('error', 0):>7}")
    for p in s.get("paired", []):
        lines.append(f"  paired {p['a']} vs {p['b']}: both {p['both_succeed']}, only {p['a']} "
                     f"{p['only_' + p['a']]}, only {p['b']} {p['only_' + p['b']]}, neither "
                     f"{p['neither']} (McNemar p = {p['mcnemar_p']:.3g})")
    for name, sens in s.get("sensitivity", {}).items():
        if sens:
            top = ", ".join(f"{r['parameter']} (r = {r['correlation']:+.2f})" for r in sens[:3])
            lines.append(f"  {name}: failure most associated with {top}")
    for name, worst in s.get("worst_runs", {}).items():
        if worst:
            w = worst[0]
            lines.append(f"  worst {name} run {w['run']} ({w['status']}, max |V_e| "
                         f"{w['max_abs_velocity_error']:.3g} ft/s, max |h_e| "
                         f"{w['max_abs_altitude_error']:.3g} ft); replay:")
            lines.append(f"    {w['command']}")
    lines.append("")
    lines.append(f"  results {s['out']}/results.parquet, summary {s['out']}/summary.json"
                 + (f", report {s['report']}" if s.get("report") else ""))
    return "\n".join(lines)


def run(args) -> int:
    from hyperftc.experiments.campaign import Campaign, resume_campaign, run_campaign

    progress = not args.quiet  # on stderr: --json's stdout stays clean
    common = dict(workers=args.workers, chunk_size=args.chunk_size, scheduler=args.scheduler,
                  progress=progress, report=not args.no_report)
    if args.resume:
        given = [f"--{k.replace('_', '-')}" for k in _DEFINITION
                 if getattr(args, k) not in (None, [], False)]
        if args.config:
            given.insert(0, "CONFIG")
        if args.out:
            given.append("--out")
        if given:
            raise UsageError(f"--resume continues the stored campaign as it was defined; "
                             f"drop {', '.join(given)}")
        from hyperftc.experiments.campaign import read_manifest

        output_path(args.resume, "--resume", "dir")
        doc = read_manifest(args.resume)["config"]
        _criteria(doc, args)
        campaign = Campaign.from_dict(doc, source=f"{args.resume}/manifest.json")
        _announce(campaign, args)
        if args.max_velocity_error is None and args.max_altitude_error is None:
            result = resume_campaign(args.resume, **common)
        else:
            result = run_campaign(campaign, args.resume, **common)
    else:
        if args.out is not None:
            output_path(args.out, "--out", "dir")
        doc, source = build_document(args)
        campaign = Campaign.from_dict(doc, source=source)
        _announce(campaign, args, say=False)  # its checks, before the folder is chosen
        out = args.out
        if out is None:
            if campaign.kind != "boundary":
                raise UsageError("give --out DIR (the campaign folder), or --resume DIR")
            out = _default_out(campaign)
        _announce(campaign, args)
        result = run_campaign(campaign, out, **common)
    if result.summary.get("kind") == "boundary":
        from hyperftc.experiments.campaign.boundary_stats import format_boundary_summary

        text = format_boundary_summary(result.summary)
    else:
        text = None if args.json else format_summary(result.summary)
    if args.json:
        print_json(result.summary)
    else:
        print(text)
    return 0


def _default_out(campaign) -> str:
    """``results/NAME-HASH`` for a boundary campaign given without --out."""
    from pathlib import Path

    out = Path("results") / f"{campaign.name}-{campaign.hash()[:8]}"
    return str(output_path(str(out), "--out", "dir"))  # created (with results/) by the run


def _announce(campaign, args=None, say: bool = True) -> None:
    """A boundary campaign says how many runs it will do at most before it starts (stderr),
    once its options are checked."""
    import sys

    if campaign.kind != "boundary":
        return
    if args is not None and args.scheduler:
        raise UsageError("a boundary campaign runs on local processes (--workers), not on Dask "
                         "(drop --scheduler)")
    if not say:
        return
    from hyperftc.experiments.campaign.boundary_run import max_runs

    print(f"boundary campaign {campaign.name}: at most {max_runs(campaign)} runs "
          f"({campaign.runs} draws x {len(campaign.controllers)} controllers x "
          f"{campaign.boundary.runs_per_pair}; finished chunks are not repeated)",
          file=sys.stderr, flush=True)
