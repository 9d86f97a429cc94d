"""Shared CLI plumbing: one-line errors with exit status 2, JSON output, vehicle options."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

import numpy as np

from hyperftc.errors import UsageError  # noqa: F401 - defined there, importable here
from hyperftc.fileio import check_target, to_jsonable  # noqa: F401 - re-exported for the commands

#: Default cap on the runs one command may start (``--max-runs`` overrides it).
MAX_RUNS = 2000
#: ``reproduce``'s default cap: its default study (single runs, three sweeps, the realistic
#: study with its margins, tables and rate sweep) counts about 2,150 runs at most, so the
#: cap that catches a mistaken grid sits above that, not inside it.
REPRODUCE_MAX_RUNS = 5000


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit status 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        raise UsageError(f"{self.prog}: {message}")


def add_vehicle_options(p: argparse.ArgumentParser, nominal: bool = True) -> None:
    """``--vehicle`` and ``--set`` (and, for commands that fly a controller, ``--nominal-set``)."""
    g = p.add_argument_group("vehicle")
    g.add_argument("--vehicle", metavar="NAME|TOML", help="a packaged vehicle: paper (the "
                   "default, hyperftc/data/vehicle.toml), parker2007 (Parker et al. 2007, "
                   "rigid) or winged-cone (NASA's generic hypersonic vehicle, its own layout: "
                   "docs/winged_cone.md); or a complete flexible-vehicle parameter file")
    g.add_argument("--set", metavar="NAME=VALUE", action="append", default=[],
                   help="override one vehicle parameter, e.g. --set CD_0=0.010131 (repeatable)"
                   + ("; the controller's model follows unless --nominal-set is given" if nominal else ""))
    if nominal:
        g.add_argument("--nominal-set", metavar="NAME=VALUE", action="append", default=[],
                       help="the controller's model is --vehicle with these overrides (not "
                            "--set's): the plant and the model differ (repeatable)")


def vehicle_fields(args) -> dict:
    """The run description's vehicle fields (:data:`~hyperftc.simulation.batch.VEHICLE_FIELDS`)
    from ``--vehicle``, ``--set`` and ``--nominal-set``: the plant is ``--vehicle`` with
    ``--set``; the controller's model is ``--vehicle`` with ``--nominal-set`` when given,
    else the plant.  Checked here (an unknown name or a bad file fails before any run)."""
    from hyperftc.vehicle.model import vehicle_spec

    path = getattr(args, "vehicle", None)
    if path is not None and not path.strip():
        raise UsageError("--vehicle: the file name is empty")
    spec = vehicle_spec(path)
    plant = parse_assignments(getattr(args, "set", []) or [], "--set")
    given = getattr(args, "nominal_set", None) or []
    model = parse_assignments(given, "--nominal-set") if given else plant
    out = {"vehicle": spec, "vehicle_overrides": plant, "nominal_overrides": model}
    from hyperftc.simulation.batch import Case, build_vehicles

    build_vehicles(Case(**out))  # unknown parameter names fail here, with their flag's values
    return out


def add_conditions_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("flight conditions (docs/conditions.md)")
    g.add_argument("--conditions", metavar="NAME|FILE", default=None,
                   help=f"a preset ({preset_names()}) or a TOML file (default ideal)")
    g.add_argument("--condition", metavar="KEY=VALUE", action="append", default=[],
                   help="override one setting, e.g. delay.elevator=0.03 or "
                        "actuators.elevator_wn=30 or sensors.noise.Q=0.002 (repeatable)")


def preset_names() -> str:
    """The packaged conditions presets, for help texts."""
    from hyperftc.conditions import Conditions

    return ", ".join(Conditions.names())


def conditions_from_args(args):
    """The :class:`~hyperftc.conditions.Conditions` named by ``--conditions`` / ``--condition``."""
    from hyperftc.conditions import as_conditions, parse_override

    cond = as_conditions(getattr(args, "conditions", None))
    items = getattr(args, "condition", None) or []
    if items:
        cond = cond.replace(**dict(parse_override(i) for i in items))
    return cond


def vehicle_from_args(args):
    """The plant named by ``--vehicle`` and ``--set`` (a :class:`~hyperftc.vehicle.Vehicle`)."""
    from hyperftc.simulation.batch import Case, build_vehicles

    return build_vehicles(Case(**vehicle_fields(args)))[0]


def parse_assignments(items: list[str], flag: str) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise UsageError(f"{flag} expects NAME=VALUE, got {item!r}")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise UsageError(f"{flag} {name}: {value!r} is not a number") from None
    return out


def int_at_least(minimum: int):
    """An argparse type: an integer >= ``minimum``."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {v}")
        return v

    parse.__name__ = f"integer >= {minimum}"
    return parse


def json_object(text: str | None, flag: str) -> dict:
    """Parse a JSON object given on the command line (empty when not given)."""
    if not text:
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UsageError(f"{flag} is not valid JSON: {exc.msg}") from None
    if not isinstance(value, dict):
        raise UsageError(f"{flag} must be a JSON object")
    return value


def finite_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return v


def print_json(obj: Any) -> None:
    json.dump(to_jsonable(obj), sys.stdout, indent=2)
    sys.stdout.write("\n")


def output_path(path: str | None, flag: str, kind: str = "file"):
    """The checked target of an output option (None when not given): refuses an empty
    name, a target that exists and is not a regular file (or folder), a system tree, a
    missing or unwritable parent and an over-long name, before any work starts."""
    if path is None:
        return None
    return check_target(path, kind, flag)


def add_run_options(p: argparse.ArgumentParser, strict: bool = True, cap: bool = True,
                    runs: str = "any run", max_runs: int = MAX_RUNS) -> None:
    """``--strict`` (exit 1 when a run diverged) and ``--max-runs`` (the grid cap)."""
    if strict:
        p.add_argument("--strict", action="store_true",
                       help=f"exit with status 1 when {runs} diverged (default: 0, a divergence "
                            "is a result)")
    if cap:
        p.add_argument("--max-runs", type=int_at_least(1), default=max_runs, metavar="N",
                       help=f"refuse to start more than N runs (default {max_runs:,})")


def grid_size(spec: str, flag: str = "--loss") -> int:
    """Number of points of a ``START:STOP:STEP`` or ``a,b,c`` grid, checked to be finite
    and at most 10^7 before the grid is built (refuses inf, NaN and overflowing steps)."""
    parts = str(spec).split(":")
    if len(parts) != 3:
        return len(str(spec).split(","))
    try:
        a, b, step = (float(x) for x in parts)
    except ValueError:
        raise UsageError(f"{flag} {spec!r}: START, STOP and STEP must be numbers") from None
    if not all(math.isfinite(v) for v in (a, b, step)):
        raise UsageError(f"{flag} {spec!r}: START, STOP and STEP must be finite")
    if step <= 0 or b < a:
        raise UsageError(f"{flag} {spec!r}: need STEP > 0 and STOP >= START")
    with np.errstate(all="ignore"):
        n = (b - a) / step + 1.0
    if not math.isfinite(n) or n > 1e7:
        raise UsageError(f"{flag} {spec!r} has too many points ({n:.3g})")
    return int(n)


def check_run_count(n: int, cap: int, what: str, detail: str | None = "") -> None:
    """Refuse more than ``cap`` runs, else say on stderr how many runs will be done
    (unless ``detail`` is None: only the check)."""
    if n > cap:
        raise UsageError(f"{what} would start {n:,} runs, more than --max-runs {cap:,}; "
                         "use a coarser grid or raise --max-runs")
    if detail is None:
        return
    print(f"hyperftc: {what}: {n:,} run{'s' if n != 1 else ''}{detail}", file=sys.stderr,
          flush=True)


def controller_spec(name: str, config: str | None, flag: str = "--controller-config"):
    """The controller of ``--controller NAME`` with ``--controller-config JSON|FILE.toml``:
    a JSON object of parameters (it may not rename the controller), or a TOML file as
    ``hyperftc tune`` writes (its controller must be NAME)."""
    if config is None:
        return name
    from hyperftc.controllers.registry import read_controller_config

    text = str(config).strip()
    if text.startswith("{"):
        params = json_object(text, flag)
        for key in ("name", "label", "configuration"):
            if key in params:
                raise UsageError(f"{flag} may not contain {key!r}; choose the controller "
                                 "with --controller")
    return read_controller_config(text, name)
