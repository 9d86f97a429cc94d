"""``hyperftc trim``: trim and linear analysis at a flight condition."""

from __future__ import annotations

from hyperftc.cli.common import add_vehicle_options, finite_float, print_json, vehicle_from_args


def register(sub) -> None:
    p = sub.add_parser("trim", help="trim the vehicle and analyse its linearisation",
                       description="Trim the vehicle at a flight condition (eqs. 1-6) and "
                                   "print the equilibrium, poles, modes and zeros.")
    p.add_argument("--velocity", type=finite_float, default=None,
                   help="ft/s (default: the vehicle's reference condition, 8000 for the paper's)")
    p.add_argument("--altitude", type=finite_float, default=None,
                   help="ft (default: the vehicle's reference condition, 80000 for the paper's)")
    p.add_argument("--flight-path-angle", type=finite_float, default=0.0, help="rad (default 0)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    add_vehicle_options(p, nominal=False)
    p.set_defaults(func=run)


#: A pole counts as unstable when its real part exceeds this (rad/s); the phugoid and the
#: altitude mode sit within it of the imaginary axis and are reported as marginal.
UNSTABLE_TOL = 1e-3


def analyse(vehicle, velocity, altitude, gamma=0.0) -> dict:
    t = vehicle.trim(velocity, altitude, gamma)
    lm = vehicle.linearize(t)
    poles = lm.poles()
    out = t.as_dict()
    out.update({
        "dynamic_pressure": vehicle.dynamic_pressure(velocity, altitude),
        "forces": vehicle.forces(t.state, t.control)._asdict(),
        "poles": poles,
        "unstable_poles": int(sum(p.real > UNSTABLE_TOL for p in poles)),
        "marginal_poles": int(sum(abs(p.real) <= UNSTABLE_TOL for p in poles)),
        "modes": [{"name": m.name, "eigenvalue": m.eigenvalue, "frequency": m.frequency,
                   "damping": m.damping} for m in lm.modes()],
        "zeros_elevator_to_altitude": lm.zeros("delta_e", "h"),
        "zeros_elevator_to_flight_path": lm.zeros("delta_e", "gamma"),
    })
    return out


def analyse_own_layout(vehicle, velocity, altitude, gamma=0.0) -> dict:
    """:func:`analyse` for a vehicle with its own layout (the winged cone): the trim, its
    forces and the poles of its linearisation."""
    t = vehicle.trim(velocity, altitude, gamma)
    poles = vehicle.linearize(t).poles()
    out = t.as_dict()
    out.update({"state_names": list(vehicle.state_names), "state": list(map(float, t.state)),
                "control": list(map(float, t.control)),
                "forces": vehicle.forces(t.state, t.control)._asdict(), "poles": poles,
                "unstable_poles": int(sum(p.real > UNSTABLE_TOL for p in poles)),
                "marginal_poles": int(sum(abs(p.real) <= UNSTABLE_TOL for p in poles))})
    return out


def format_own_layout(r: dict) -> str:
    lines = [f"Trim at V = {r['velocity']:,.1f} ft/s, h = {r['altitude']:,.1f} ft, "
             f"gamma = {r['flight_path_angle']:g} rad", "",
             f"  angle of attack   alpha   {r['alpha_deg']:10.4f} deg",
             f"  elevator          delta_e {r['elevator_deg']:10.4f} deg",
             f"  throttle          beta    {r['beta']:10.5f}",
             f"  residual (scaled)         {r['residual']:.1e}", "",
             "  forces: " + ", ".join(f"{k} = {v:,.1f}" for k, v in r["forces"].items()), "",
             "  poles: " + ", ".join(f"{p.real:+.4f}{p.imag:+.4f}j" for p in r["poles"]),
             f"  unstable poles: {r['unstable_poles']} (Re > {UNSTABLE_TOL:g}); "
             f"marginal (|Re| <= {UNSTABLE_TOL:g}): {r['marginal_poles']}"]
    return "\n".join(lines)


def format_report(r: dict) -> str:
    lines = [
        f"Trim at V = {r['velocity']:,.1f} ft/s, h = {r['altitude']:,.1f} ft, "
        f"gamma = {r['flight_path_angle']:g} rad   (qbar = {r['dynamic_pressure']:,.1f} psf)",
        "",
        f"  angle of attack   alpha   {r['alpha_deg']:10.4f} deg",
        f"  elevator          delta_e {r['elevator_deg']:10.4f} deg",
        f"  fuel equiv. ratio phi     {r['phi']:10.5f}",
        "  elastic deflections eta  " + "  ".join(f"{e:+.5f}" for e in r["eta"]),
        f"  residual (scaled)         {r['residual']:.1e}",
        "",
        "  forces: " + ", ".join(f"{k} = {v:,.1f}" for k, v in r["forces"].items()),
        "",
        f"  {'mode':<26}{'eigenvalue':>30}{'freq rad/s':>12}{'damping':>10}",
    ]
    for m in r["modes"]:
        ev = m["eigenvalue"]
        ev_s = f"{ev.real:+.4f} {'+' if ev.imag >= 0 else '-'} {abs(ev.imag):.4f}j"
        lines.append(f"  {m['name']:<26}{ev_s:>30}{m['frequency']:>12.4f}{m['damping']:>10.4f}")
    lines.append(f"  unstable poles: {r['unstable_poles']} (Re > {UNSTABLE_TOL:g}); "
                 f"marginal (|Re| <= {UNSTABLE_TOL:g}): {r['marginal_poles']}")
    lines.append("")
    for key, label in (("zeros_elevator_to_altitude", "delta_e -> h"),
                       ("zeros_elevator_to_flight_path", "delta_e -> gamma")):
        real = [z for z in r[key] if abs(z.imag) < 1e-9 and abs(z) > 1e-6]
        rhp = [z.real for z in real if z.real > 0]
        lines.append(f"  real zeros {label:<18}" + ", ".join(f"{z.real:+.4f}" for z in real)
                     + (f"   (non-minimum phase: {', '.join(f'{z:.3f}' for z in rhp)})" if rhp else ""))
    return "\n".join(lines)


def run(args) -> int:
    vehicle = vehicle_from_args(args)
    V = vehicle.params.cruise_velocity if args.velocity is None else args.velocity
    h = vehicle.params.cruise_altitude if args.altitude is None else args.altitude
    own = not hasattr(vehicle, "dynamic_pressure")  # a vehicle with its own layout
    r = (analyse_own_layout if own else analyse)(vehicle, V, h, args.flight_path_angle)
    if args.json:
        print_json(r)
    else:
        print((format_own_layout if own else format_report)(r))
    return 0
