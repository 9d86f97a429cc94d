"""The shipped table of dynamic ceilings (docs/ceiling.md §6) against what it bounds, and the
``hyperftc ceiling`` command's static answer and its refusals.

| check | what it verifies |
|---|---|
| controllers below it | no shipped controller tolerates a swept loss above the dynamic ceiling of its conditions |
| ideal | the ideal world's dynamic ceiling of level flight is the static one to 0.02; no preset's exceeds the ideal one |
| CLI | the static ceiling from the onset; bad input refused with one line, exit 2 |
"""

from __future__ import annotations

import pytest

pytest.importorskip("casadi")

def test_no_shipped_controller_beats_the_dynamic_ceiling():
    """No shipped controller tolerates a loss on the sweeps' grid (0.05) above the shipped
    dynamic ceiling of its conditions, in either scenario, under any preset: every
    controller is a command history, and the ceiling is the best one the optimiser found
    (a lower bound on the true limit, tight to about 0.01: docs/ceiling.md §7), so a shipped
    controller 0.05 above it would show the ceiling wrong."""
    from hyperftc.controllers.registry import available
    from hyperftc.experiments.ceilings import load
    from hyperftc.experiments.sweep import run_sweep

    entries = [e for e in load() if e["latency"] == 0.0 and e["onset"] == 50.0]
    assert {e["conditions"] for e in entries} >= {"ideal", "realistic", "wiese2015"}
    controllers = [c for c in available() if c != "open-loop"]
    checked = 0
    for e in entries:
        assert e["dynamic_ceiling"] <= e["static_ceiling"] + 1e-9
        losses = [round(0.05 * k, 2) for k in range(1, 13) if 0.05 * k > e["dynamic_ceiling"] + 1e-9]
        if not losses:
            continue
        res = run_sweep(e["scenario"], controllers, losses, 50.0, progress=False, ceiling=False,
                        conditions=None if e["conditions"] == "ideal" else e["conditions"], workers=1)
        for name, r in res["controllers"].items():
            beat = [n for n, c in zip(losses, r["class"]) if c == "tolerated"]
            assert not beat, (f"{name} tolerates {beat} above the dynamic ceiling "
                              f"{e['dynamic_ceiling']} ({e['scenario']}, {e['conditions']})")
            checked += len(losses)
    assert checked > 0


def test_shipped_ideal_ceiling_is_the_static_one():
    """In the ideal world (instant actuators, no delay, the loss known at once) the dynamic
    ceiling of level flight is within 0.02 of the static one; under every other preset it is
    no higher than the ideal one."""
    from hyperftc.experiments.ceilings import load

    by = {(e["conditions"], e["scenario"], e["onset"], e["latency"]): e for e in load()}
    ideal = by[("ideal", "cruise", 50.0, 0.0)]
    assert ideal["static_ceiling"] - ideal["dynamic_ceiling"] <= 0.02 + 1e-9
    for (_c, s, o, _lat), e in by.items():
        assert e["replay"].get("passed") or e["dynamic_ceiling"] == 0.0
        base = by.get(("ideal", s, o, 0.0))
        if base is not None:
            assert e["dynamic_ceiling"] <= base["dynamic_ceiling"] + 1e-9


def test_ceiling_cli_static_and_bad_input(capsys):
    """``hyperftc ceiling --json`` gives the static ceiling from the onset; bad input exits 2
    with one line."""
    import json

    from hyperftc.cli.main import main

    assert main(["ceiling", "--scenario", "cruise", "--conditions", "realistic", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert 0.5 < out["static_ceiling"] < 0.53
    for bad in (["--onset", "-1"], ["--onset", "nan"], ["--onset", "600"], ["--resolution", "0"],
                ["--horizon", "0"], ["--conditions", "nosuch"]):
        assert main(["ceiling", "--dynamic", *bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("hyperftc: error:")
