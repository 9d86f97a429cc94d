"""report.html and summary.md of ``hyperftc reproduce``, from one list of sections: the
executive summary first (:mod:`hyperftc.experiments.study_summary`), then the evidence,
each section naming the conditions it uses (docs/simulation.md §9, "The study report")."""

from __future__ import annotations

import math
from pathlib import Path

from hyperftc.reports.phrasing import or_word

#: The anchors of the report's sections (the summary links to them).
IDS = {"summary": "summary", "claims": "claims", "ceilings": "ceilings",
       "certificate": "certificate", "realistic": "realistic", "delay": "delay",
       "adaptation": "adaptation", "compare": "compare-{}", "figures": "figures"}
#: Meanings of the words and dashes of the tables.
NONE_LOSS = "none: not even the fault-free run is tolerated"
NOT_SHIPPED = "not shipped"  # a dynamic ceiling not computed for these conditions


def write(out: Path, summary: dict, sweeps: dict, figs: list) -> None:
    """summary.md and report.html into ``out`` (both atomic)."""
    from hyperftc._version import __version__
    from hyperftc.fileio import atomic_write_text
    from hyperftc.reports.html import build_report, markdown_report

    secs = sections(summary, sweeps, figs)
    head = f"hyperftc {__version__}: {title(summary)}"
    runs = summary.get("runs_total") or {"flown": None, "reused": summary["runs_reused"]}
    flown = "" if runs["flown"] is None else f"{runs['flown']:,} runs flown, "
    sub = (f"Computed in {summary['elapsed_s']:.0f} s ({flown}{runs['reused']:,} reused). "
           "Every number is computed by this run except the paper's, quoted from its Section 4.")
    flew = vehicle_text(summary)
    if flew:
        sub += f" {flew}"
    atomic_write_text(out / "summary.md", markdown_report(head, secs, sub, figure_base=out),
                      make_parents=True)
    build_report(out / "report.html", head, secs, subtitle=sub)


def vehicle_text(summary: dict) -> str:
    """The sentence naming the vehicle flown when it is not the paper's (its claims are then
    checked against another vehicle, as they stand), else ''."""
    name = summary.get("vehicle")
    over = {**(summary.get("vehicle_overrides") or {})}
    if name in (None, "paper") and not over and not summary.get("nominal_overrides"):
        return ""
    what = name if isinstance(name, str) else "a vehicle given as a parameter table"
    if over:
        what += " with " + ", ".join(f"{k} = {v:g}" if isinstance(v, (int, float)) else f"{k} = {v}"
                                     for k, v in sorted(over.items()))
    return (f"Vehicle flown: {what}, not the paper's; the paper's claims are checked against it "
            "as they stand.")


def title(summary: dict) -> str:
    """"reproduced" only when every claim of the paper holds in its conditions."""
    from hyperftc.reports.phrasing import study_title

    own = [c for c in summary["claims"] if not c.get("recheck")]
    return "L1 adaptive loss fault-tolerance, " + study_title(sum(c["holds"] for c in own), len(own))


def conditions_name(summary: dict) -> str:
    return (summary.get("conditions") or {}).get("name", "ideal")


def sections(summary: dict, sweeps: dict, figs: list) -> list[dict]:
    """Every section of the report, the executive summary first."""
    from hyperftc.experiments.study_summary import summary_section

    cond = conditions_name(summary)
    secs = [summary_section(summary), _claims(summary, cond), _ceilings(summary, sweeps, figs, cond),
            _certificate(summary)]
    if summary.get("realistic"):
        secs += realistic_sections(summary["realistic"], figs, summary["criteria"])
    secs.append(_figures(summary, figs, cond))
    return secs


def _claims(summary: dict, cond: str) -> dict:
    claims = summary["claims"]
    own = [c for c in claims if not c.get("recheck")]
    real = [c for c in claims if c.get("recheck")]
    text = (f"**Conditions: {world_text(cond)}** for the paper's claims"
            + (f"; the last {len(real)} rows check its comparative claims again **under realistic "
               f"conditions** ([section](#{IDS['realistic']}))" if real else "") + ". "
            f"{sum(c['holds'] for c in own)} of {len(own)} of the paper's claims hold in its "
            "conditions" + (f", {sum(c['holds'] for c in real)} of {len(real)} under realistic "
                            "conditions" if real else "") + ". "
            f"Fault onset {summary['onset']:g} s; a run is judged from "
            f"{summary['criteria']['settle']:g} s after it.")
    return {"title": "Claims of the paper against our runs", "id": IDS["claims"], "text": text,
            "tables": [{"caption": "Claims", "columns": ["claim", "conditions", "paper", "ours",
                                                         "holds", "note"],
                        "rows": [[c["claim"], c.get("conditions", cond), c["paper"], c["ours"],
                                  c["holds"], c["note"]] for c in claims]}]}


def world_text(cond: str) -> str:
    """The conditions in words."""
    if cond == "ideal":
        return ("the paper's ideal world (the controller's model is the plant, instant actuators, "
                "no delay, no noise)")
    return f"the {cond} preset (docs/conditions.md)"


def loss_summary(sweeps: dict) -> dict:
    """Per scenario: the static and dynamic ceilings and each controller's tolerated losses."""
    from hyperftc.experiments.ceilings import lookup

    out = {}
    for s, sw in sweeps.items():
        dyn = lookup(s, sw.get("conditions"), sw.get("onset", 50.0))
        out[s] = {"ceiling": sw.get("ceiling"),
                  "dynamic_ceiling": None if dyn is None else dyn["dynamic_ceiling"],
                  **{name: {"max_tolerated_loss": c["max_tolerated_loss"],
                            "max_tolerated_anywhere": c["max_tolerated_anywhere"],
                            "gap_to_ceiling": c.get("gap_to_ceiling")}
                     for name, c in sw["controllers"].items()}}
    return out


def loss_table(table: dict, caption: str) -> dict:
    """The largest tolerated loss of every controller beside the ceilings (``table``:
    :func:`loss_summary`)."""
    names = list(dict.fromkeys(n for t in table.values() for n in t
                               if n not in ("ceiling", "dynamic_ceiling")))
    rows = [[s, t["ceiling"], or_word(t.get("dynamic_ceiling"), NOT_SHIPPED),
             *[or_word(t[n]["max_tolerated_loss"]) for n in names]] for s, t in table.items()]
    return {"caption": f"{caption} ({NONE_LOSS}; dynamic ceiling {NOT_SHIPPED}: not computed for "
                       "these conditions)",
            "columns": ["scenario", "static ceiling", "dynamic ceiling", *names], "rows": rows}


def _ceiling_table() -> dict:
    """The shipped dynamic ceilings (docs/ceiling.md §6)."""
    from hyperftc.experiments.ceilings import load

    rows = [[e["conditions"], e["scenario"], e["onset"], e["latency"], round(e["static_ceiling"], 3),
             e["dynamic_ceiling"], e["replay"].get("max_abs_altitude_error")] for e in load()]
    return {"caption": "Dynamic ceilings, every preset (latency: from the onset until the loss is "
                       "known)", "dash": "not replayed",
            "columns": ["conditions", "scenario", "onset s", "latency s", "static ceiling",
                        "dynamic ceiling", "replay max |h_e| ft"], "rows": rows}


def _sweep_rows(sw: dict) -> dict:
    names = list(sw["controllers"])
    rows = []
    for i, n in enumerate(sw["losses"]):
        row = [n]
        for name in names:
            c = sw["controllers"][name]
            row += [c["class"][i], c["max_abs_velocity_error"][i], c["max_abs_altitude_error"][i],
                    c.get("elevator_rate_rms_dps", [math.nan] * len(sw["losses"]))[i]]
        rows.append(row)
    cols = ["loss"] + [f"{name} {q}" for name in names
                       for q in ("class", "max|V_e| ft/s", "max|h_e| ft", "elev. rate rms deg/s")]
    return {"caption": f"Sweep, {sw['scenario']}", "columns": cols, "rows": rows,
            "dash": "not measured (the run diverged first)"}


def _ceilings(summary: dict, sweeps: dict, figs: list, cond: str) -> dict:
    mech = summary["mechanisms_cruise"]
    return {
        "title": f"Fault tolerance and its ceilings ({cond} conditions)", "id": IDS["ceilings"],
        "text": (f"Conditions: {world_text(cond)}. The static ceiling is the largest loss any "
                 "controller could hold in quasi-steady flight along the reference with the "
                 "elevator limits: 1 - max |delta_e_trim| / delta_e_max. The dynamic ceiling is the "
                 "largest step loss from which some admissible command history recovers the "
                 "vehicle, found by optimal control and replayed through the simulator "
                 "(docs/ceiling.md; shipped table, every preset, recomputed by python -m "
                 "hyperftc.experiments.ceilings)."),
        "tables": [loss_table(summary["sweeps"], f"Largest tolerated loss, {cond} conditions"),
                   _ceiling_table(),
                   {"caption": f"L1 fault-tolerance mechanisms (Sec. 2.2), level flight ({NONE_LOSS})",
                    "columns": ["L1 variant", "largest tolerated loss"],
                    "rows": [[k, or_word(v)] for k, v in mech.items()]}]
                  + [_sweep_rows(sw) for sw in sweeps.values()],
        "figures": [f for f in figs if "fault_tolerance" in f["path"] and "realistic" not in f["path"]],
    }


def _certificate(summary: dict) -> dict:
    return {"title": "L1 stability certificate (the paper's L1 design)", "id": IDS["certificate"],
            "text": ("A property of the design, not of a run: ||G(s)||_L1 L < 1 per loop, "
                     "G(s) = (s + K)^-1 (1 - D(s)), L = kappa K (docs/control.md)."),
            "tables": [{"caption": "Certificate", "dash": "not defined",
                        "columns": ["loop", "K", "bandwidth", "||G||_L1", "L", "product",
                                    "satisfied", "min bandwidth"],
                        "rows": [[c["loop"], c["K"], c["bandwidth"], c["l1_norm"], c["bound"],
                                  c["product"], c["satisfied"], c["min_bandwidth"]]
                                 for c in summary["certificate"].values()]}]}


def _figures(summary: dict, figs: list, cond: str) -> dict:
    from hyperftc.experiments.reproduce import RUN_COLUMNS

    return {"title": f"Single runs ({cond} conditions; analogues of the paper's Figs. 3-13)",
            "id": IDS["figures"],
            "text": (f"Conditions: {world_text(cond)}. PID and L1 (the paper's gains and design) "
                     "overlaid where the paper does; a run that diverges is drawn until it does, and "
                     "where it would squash the others it leaves the axis, named off scale."),
            "tables": [{"caption": "Single runs: tracking, effort and smoothness",
                        "dash": "not measured (the run diverged first)",
                        "columns": ["scenario", "controller", "loss", "status"]
                        + [c for c, _ in RUN_COLUMNS],
                        "rows": [[r["scenario"], r["controller"], r["loss"], r["status"]]
                                 + [r[k] for _, k in RUN_COLUMNS] for r in summary["runs"]]}],
            "figures": [f for f in figs if not any(k in f["path"] for k in
                                                   ("fault_tolerance", "delay", "adaptation"))]}


# --------------------------------------------------------------------------- realistic part
def margin_rows(margins: dict) -> tuple[list[str], list[list]]:
    """The margins table: controller, scenario, loss, delay margin, gain margins (nonlinear)
    and the linear delay and disk margins ("none": the run fails with nothing added)."""
    cols = ["controller", "scenario", "loss", "delay margin s", "gain up", "gain down",
            "linear delay margin s", "disk margin"]
    rows = []
    for c, by_s in margins["controllers"].items():
        for s, by_n in by_s.items():
            for n, e in by_n.items():
                def pick(key, ch="elevator"):
                    v = e.get(key)
                    return v.get(ch) if isinstance(v, dict) else v
                rows.append([c, s, float(n), or_word(e.get("time_delay_margin_s")),
                             or_word(pick("gain_margin_up")), or_word(pick("gain_margin_down")),
                             pick("linear_time_delay_margin_s"), pick("disk_margin")])
    return cols, rows


def margin_gap(margins: dict, criteria: dict) -> str:
    """The sentence on the largest gap between a nonlinear and a linear delay margin."""
    gaps = []
    for c, by_s in margins["controllers"].items():
        for s, by_n in by_s.items():
            for n, e in by_n.items():
                nl, lin = e.get("time_delay_margin_s"), e.get("linear_time_delay_margin_s")
                if nl is not None and lin is not None:
                    gaps.append((abs(lin - nl), c, s, float(n), nl, lin))
    if not gaps:
        return ""
    _, c, s, n, nl, lin = max(gaps)
    return (f"The two delay margins answer different questions and differ most for {c} ({s}, loss "
            f"{n:g}: {1000 * nl:.0f} ms nonlinear against {1000 * lin:.0f} ms linear). The nonlinear "
            "margin is the delay added to these conditions at which the run stops being tolerated "
            f"by the sweeps' criterion (|V_e| <= {criteria['V_tol']:g} ft/s and |h_e| <= "
            f"{criteria['h_tol']:g} ft from {criteria['settle']:g} s after the onset and, with a rate "
            "limit, the elevator rate rule); the linear one is the loop-break phase margin of the "
            "loop linearised at the operating point under the same conditions (actuators, delays "
            "and model errors; no noise, rate limits or projection bounds). docs/control.md, "
            "section \"Delay margin gap\", explains what remains of the difference.")


def _delay_table(delay: dict) -> dict:
    return {"caption": f"Largest tolerated loss, level flight, ideal conditions plus a delay "
                       f"({NONE_LOSS})",
            "columns": ["controller", *[f"{d} ms" for d in delay["delays_ms"]]],
            "rows": [[c, *[or_word(x) for x in v]] for c, v in delay["max_tolerated_loss"].items()]}


def _compare_table(table: dict) -> dict:
    runs = (table.get("settings") or {}).get("mc_runs")
    cols = ["controller", "cruise", "manoeuvre", "delay margin s", "elevator rate rms deg/s",
            "nominal max |h_e| ft (manoeuvre)", f"MC success of {runs} runs (95 % interval)",
            "tuning budget"]
    rows = []
    for name, r in table["controllers"].items():
        mc = r.get("monte_carlo")
        rows.append([name, or_word(r["max_tolerated_loss"]["cruise"]),
                     or_word(r["max_tolerated_loss"]["maneuver"]),
                     or_word(r.get("time_delay_margin_s")), r.get("elevator_rate_rms_dps"),
                     r["nominal"]["maneuver"]["max_abs_altitude_error"],
                     "not run" if not mc else f"{100 * mc['success_rate']:.0f} % "
                     f"({100 * mc['interval'][0]:.0f}-{100 * mc['interval'][1]:.0f} %)",
                     (r.get("tuning") or {}).get("budget", "not tuned")])
    ref = table.get("refine")
    if not ref:
        res = "losses on the grid " + str((table.get("settings") or {}).get("losses", ""))
    elif ref["realisations"] > 1:
        res = f"losses to {ref['step']:g}, held in each of {ref['realisations']} sensor-noise realisations"
    else:
        res = f"losses to {ref['step']:g}"
    return {"caption": f"Every controller on the same cases, {table['conditions']} conditions "
                       f"({res}; {NONE_LOSS}; delay margin none: the run fails with no added "
                       "delay)", "columns": cols, "rows": rows, "dash": "not measured"}


def realistic_sections(real: dict, figs: list, criteria: dict) -> list[dict]:
    """The realistic part of the report: its sweeps and margins, the ideal world with added
    delay, the delay margin against the adaptation rate, the benchmark tables."""
    cols, rows = margin_rows(real["margins"])
    secs = [{
        "title": "Under realistic conditions", "id": IDS["realistic"],
        "text": ("Conditions: the `realistic` preset (docs/conditions.md): second-order elevator at "
                 "50 rad/s, rate limits, 20 ms transport delay, sensor noise, elastic states "
                 "unmeasured and a controller model with coefficient errors. `pid` and `l1-paper` "
                 "are the paper's designs, `l1` the redesign. A result that holds only in the "
                 "ideal world shows here.\n\n" + margin_gap(real["margins"], criteria)),
        "tables": [loss_table(loss_summary(real["sweeps"]), "Largest tolerated loss, realistic "
                                                            "conditions"),
                   {"caption": "Margins, realistic conditions (nonlinear, added to the conditions; "
                               "linear in the last two columns; none: the run fails with nothing "
                               "added)", "columns": cols, "rows": rows,
                    "dash": "no operating point to linearise (diverged or at an actuator limit)"}],
        "figures": [f for f in figs if "realistic" in f["path"]],
    }, {
        "title": "Ideal world with added transport delay (level flight)", "id": IDS["delay"],
        "text": ("Conditions: ideal, with only a transport delay added on both channels (the "
                 "realistic preset's own is 20 ms): how fast each controller's tolerated loss "
                 "decays with the one imperfection the L1 literature claims a guaranteed margin "
                 "for."),
        "tables": [_delay_table(real["delay"])],
        "figures": [f for f in figs if "delay" in f["path"]],
    }]
    if real.get("adaptation"):
        from hyperftc.experiments.adaptation import report_section

        sec = report_section(real["adaptation"], figs)
        conds = " and ".join(real["adaptation"]["settings"]["conditions"])
        secs.append({**sec, "id": IDS["adaptation"], "title": f"{sec['title']} ({conds} conditions)"})
    for cond, t in (real.get("compare") or {}).items():
        secs.append({"title": f"Benchmark table, {cond} conditions",
                     "id": IDS["compare"].format(cond),
                     "text": (f"Conditions: {cond} (docs/compare.md). "
                              + " ".join(w["sentence"] for w in t["winner"].values())),
                     "tables": [_compare_table(t)]})
    return secs
