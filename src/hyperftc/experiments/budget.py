"""The identification budget: how fast a loss must be known to be held (docs/control.md, Sec. 8).

The known-loss oracle (``compensation = "known"``) is told the loss ``known_latency`` s after
its onset; until then it flies as method 1.  Flown over many realisations (sensor-noise seeds
x fault onsets) at losses near the limit, the share that holds says what an estimator that
needs that long is worth, and a controller flown on the same realisations is placed against
it.  Run::

    hyperftc budget [--conditions realistic] [--scenario cruise] [--json]

(about 20 s on two cores for the default table).
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

#: the default rows: the oracle at three latencies and the shipped l1 with and without its
#: loss detector (docs/control.md, Sec. 8)
ROWS: Mapping[str, object] = {
    "oracle, latency 0": {"name": "l1", "compensation": "known", "label": "oracle-0"},
    "oracle, latency 20 ms": {"name": "l1", "compensation": "known", "known_latency": 0.02,
                              "label": "oracle-20ms"},
    "oracle, latency 50 ms": {"name": "l1", "compensation": "known", "known_latency": 0.05,
                              "label": "oracle-50ms"},
    "l1": "l1",
    "l1 without the detector": {"name": "l1", "pitch": {"compensator_jump": 0.0},
                                "label": "l1-no-detector"},
}
LOSSES = (0.36, 0.37, 0.38, 0.40, 0.42)
SEEDS = (1, 2)  # not the table's seed (0)
ONSETS = tuple(float(t) for t in np.linspace(40.0, 200.0, 9))


def identification_budget(rows: Mapping[str, object] = ROWS, losses: Sequence[float] = LOSSES,
                          scenario: str = "cruise", conditions="realistic",
                          seeds: Sequence[int] = SEEDS, onsets: Sequence[float] = ONSETS,
                          after: float = 100.0, workers: int | None = None):
    """Share of realisations (``seeds`` x ``onsets``) each row holds at each loss, as an
    ``xarray.DataArray`` (row, loss) with the count in ``attrs["realisations"]``.  Each run
    ends ``after`` s past its onset and is judged by the sweeps' criterion."""
    import xarray as xr

    from hyperftc.conditions import as_conditions
    from hyperftc.errors import ConfigError
    from hyperftc.simulation.batch import derive, run_stored, study_base
    from hyperftc.simulation.criteria import Criteria, case_conditions, judge

    if not rows or not losses or not seeds or not onsets:
        raise ConfigError("the identification budget needs rows, losses, seeds and onsets")
    crit = Criteria()
    if after <= crit.settle:
        raise ConfigError(f"runs must last beyond the criterion's {crit.settle:g} s settling time")
    base = study_base(None)
    cond = case_conditions(as_conditions(conditions))
    cases, keys = [], []
    for row, spec in rows.items():
        for n in losses:
            for seed in seeds:
                for t0 in onsets:
                    cases.append(derive(base, scenario=scenario, controller=spec, seed=int(seed),
                                        faults=(f"loss:elevator:{n:.6g}@{t0:g}",),
                                        duration=float(t0) + after,
                                        settling_time=float(t0) + crit.settle, conditions=cond))
                    keys.append((row, n))
    results, _ = run_stored(cases, None, workers)
    held = {k: 0 for k in dict.fromkeys(keys)}
    for k, r in zip(keys, results):
        held[k] += judge(r, crit) == "tolerated"
    total = len(seeds) * len(onsets)
    data = np.array([[held[(row, n)] / total for n in losses] for row in rows])
    return xr.DataArray(data, coords={"row": list(rows), "loss": list(losses)}, dims=("row", "loss"),
                        name="share_held",
                        attrs={"realisations": total, "scenario": scenario,
                               "conditions": as_conditions(conditions).name})


def format_budget(share) -> str:
    """The table as text: how many of the realisations hold, per row and loss."""
    total = share.attrs["realisations"]
    head = f"{'':<26}" + "".join(f"{n:>7.2f}" for n in share.loss.values)
    lines = [f"held in how many of {total} realisations ({share.attrs['scenario']}, "
             f"{share.attrs['conditions']})", head]
    for row in share.row.values:
        lines.append(f"{row:<26}" + "".join(f"{round(v * total):>7d}"
                                            for v in share.sel(row=row).values))
    return "\n".join(lines)

