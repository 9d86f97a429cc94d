"""Streaming run metrics (``hyperftc.simulation.streaming``) against the history-based ones.

| check | what it verifies |
|---|---|
| sample by sample | accumulating a run's rows one at a time (the uncompiled kernel, from Python) and finalising gives the metrics `compute_metrics` computes from the whole history, to round-off, for a completed run, a diverged run (its last row has no controls) and a settling window past the end |
| in the loop | the metrics the compiled loop accumulates as it runs equal, to the bit, `compute_metrics` on the history of the same run, with the history kept or not (a one-row output block, the elevator column only); without history no arrays are returned |
| old formulas | the accumulated metrics agree with the formulas they replaced (numpy reductions over the history: pairwise sums, `np.diff`, `np.mean` of a mask) to 1e-12 |
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hyperftc.simulation import streaming as S
from hyperftc.simulation.metrics import compute_metrics, hf_content
from hyperftc.simulation.simulate import run_arrays


@pytest.mark.parametrize("scenario, controller, faults, settle, conditions", [
    ("cruise", "pid", ["loss:elevator:0.35@50"], 70.0, None),  # diverges after the fault
    ("maneuver", "l1-paper", ["loss:elevator:0.3@50"], 70.0, None),
    ("maneuver", "pid", [], 1e9, None),  # no row in the window: every row is judged
    ("cruise", "l1", ["loss:elevator:0.3@50"], 70.0, "realistic"),  # a rate limit in force
])
def test_streaming_equals_history_metrics(scenario, controller, faults, settle, conditions):
    raw = run_arrays(scenario, controller, faults, duration=150.0, conditions=conditions)
    lim = raw.conditions.elevator_rate_limit_dps
    ref = compute_metrics(raw.t, raw.xs, raw.us, raw.refs, raw.status, raw.limits, settle,
                          rate_limit_dps=lim)
    acc = S.new_accumulator(settle, raw.limits, rate_limit_dps=lim, dt=raw.dt)
    for k in range(len(raw.t)):
        S.accumulate(acc, raw.t[k], raw.xs[k], raw.refs[k], raw.us[k, 1], raw.us[k, 4], raw.us[k, 3])
    de = raw.us[:, 4]
    got = S.finalize(acc, raw.status, raw.dt, hf_content(de[np.isfinite(de)], raw.dt, 15.0))
    assert got.keys() == ref.keys()
    for k, a in ref.items():
        b = got[k]
        if isinstance(a, float) and math.isnan(a):
            assert math.isnan(b), k
        elif isinstance(a, float):
            assert b == pytest.approx(a, rel=1e-12, abs=1e-300), k
        else:
            assert b == a, k
    if faults and controller == "pid":
        assert raw.status == "diverged" and math.isnan(raw.us[-1, 4])


def _same(a: dict, b: dict) -> list[str]:
    """Keys whose values differ (NaN equals NaN)."""
    return [k for k in a if not (a[k] == b[k] or (isinstance(a[k], float) and math.isnan(a[k])
                                                   and math.isnan(b[k])))]


@pytest.mark.parametrize("scenario, controller, faults, settle, conditions", [
    ("cruise", "pid", ["loss:elevator:0.35@50"], 70.0, None),  # diverges: stops with NaN controls
    ("maneuver", "l1", ["loss:elevator:0.3@40"], 20.0, "realistic"),
    ("maneuver", "mrac", ["stuck:elevator:0.05@30"], 0.0, "realistic"),
])
def test_loop_accumulates_the_history_metrics_to_the_bit(scenario, controller, faults, settle,
                                                         conditions):
    kw = dict(duration=120.0, conditions=conditions, settling_time=settle, seed=4)
    full = run_arrays(scenario, controller, faults, **kw)
    bare = run_arrays(scenario, controller, faults, history=False, **kw)
    ref = compute_metrics(full.t, full.xs, full.us, full.refs, full.status, full.limits, settle,
                          rate_limit_dps=full.conditions.elevator_rate_limit_dps)
    assert _same(ref, full.metrics()) == []
    assert _same(ref, bare.metrics()) == []
    assert bare.xs.shape[0] == 0 and bare.t.shape[0] == 0 and bare.de_col.shape == (len(full.t),)
    np.testing.assert_array_equal(bare.de_col, full.us[:, 4])  # NaN where the run stopped
    assert bare.status == full.status


def _old_metrics(t, xs, us, refs, limits, settle, lim):
    """The numpy formulas the accumulator replaced (an independent computation)."""
    i0 = int(np.searchsorted(t, settle))
    i0 = 0 if i0 >= len(t) else i0
    eV, eh = xs[i0:, 0] - refs[i0:, 0], xs[i0:, 1] - refs[i0:, 2]
    dt = t[1] - t[0]
    de, phi = us[:, 4], us[:, 1]
    ok = np.isfinite(de)
    de, phi = de[ok], phi[ok]
    cmd = us[i0:, 3]
    rate = np.degrees(np.diff(cmd[np.isfinite(cmd)])) / dt
    fin = lambda a: a[np.isfinite(a)]  # noqa: E731
    return {"max_abs_velocity_error": np.abs(fin(eV)).max(),
            "rms_velocity_error": np.sqrt(np.mean(fin(eV) ** 2)),
            "rms_altitude_error": np.sqrt(np.mean(fin(eh) ** 2)),
            "elevator_effort_rms_deg": np.degrees(np.sqrt(np.mean((de - de[0]) ** 2))),
            "elevator_rate_rms_dps": np.degrees(np.sqrt(np.mean((np.diff(de) / dt) ** 2))),
            "phi_effort_rms": np.sqrt(np.mean((phi - phi[0]) ** 2)),
            "elevator_saturation_fraction": np.mean((de <= limits[2] + 1e-9) | (de >= limits[3] - 1e-9)),
            "elevator_cmd_rate_rms_dps": np.sqrt(np.mean(rate ** 2)),
            "elevator_rate_excess_fraction": np.mean(np.abs(rate) > lim) if lim else 0.0}


def test_accumulated_metrics_agree_with_the_numpy_formulas():
    raw = run_arrays("maneuver", "pid", ["loss:elevator:0.3@40"], duration=100.0,
                     conditions="realistic", settling_time=10.0, seed=2)
    lim = raw.conditions.elevator_rate_limit_dps
    old = _old_metrics(raw.t, raw.xs, raw.us, raw.refs, raw.limits, 10.0, lim)
    new = raw.metrics()
    for k, v in old.items():
        assert new[k] == pytest.approx(float(v), rel=1e-12, abs=1e-15), k
