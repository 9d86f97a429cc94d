"""Campaign statistics: Wilson intervals, classification, sensitivity and the summary.

:func:`analyse`: success rate per controller with a Wilson interval, metric
distributions, paired comparison (exact McNemar test), sensitivity of failure to each
drawn quantity (point-biserial correlation and a standardised, lightly regularised
logistic regression) and the worst runs with a ``hyperftc simulate`` command line that
replays each of them.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np

from hyperftc.experiments.campaign.sampling import campaign_command
from hyperftc.experiments.campaign.spec import Campaign, Criteria

#: Metrics summarised as distributions in the report.
DISTRIBUTION_METRICS = ("max_abs_velocity_error", "max_abs_altitude_error",
                        "elevator_effort_rms_deg", "phi_effort_rms",
                        "elevator_saturation_fraction")


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (``(nan, nan)`` for ``n = 0``)."""
    from scipy.special import ndtri

    if n <= 0:
        return math.nan, math.nan
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in [0, n], got {successes} of {n}")
    z = float(ndtri(0.5 + confidence / 2))
    p = successes / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


def classify(df, criteria: Criteria | None = None):
    """Boolean Series: status ok, both maximum errors within the criteria and the rate rule
    of the conditions in force passed (:func:`~hyperftc.simulation.metrics.within_rate_limit`)."""
    from hyperftc.simulation.metrics import within_rate_limit

    criteria = criteria or Criteria()
    v = df["max_abs_velocity_error"].astype(float)
    h = df["max_abs_altitude_error"].astype(float)
    ok = (df["status"] == "ok") & (v <= criteria.max_velocity_error) & (h <= criteria.max_altitude_error)
    if "elevator_rate_limit_dps" in df.columns:
        cols = list(RATE_COLUMNS)
        rate_ok = [within_rate_limit(dict(zip(cols, r)), criteria.rate_rms_ratio,
                                     criteria.rate_excess_fraction)
                   for r in df[cols].itertuples(index=False, name=None)]
        ok = ok & np.asarray(rate_ok, dtype=bool)
    return ok


def _severity(df, criteria: Criteria):
    v = df["max_abs_velocity_error"].astype(float) / criteria.max_velocity_error
    h = df["max_abs_altitude_error"].astype(float) / criteria.max_altitude_error
    s = np.fmax(v.to_numpy(), h.to_numpy())
    s = np.where(df["status"].to_numpy() == "ok", s, np.inf)
    return np.where(np.isnan(s), np.inf, s)


def _stats(x: np.ndarray) -> dict:
    x = x[np.isfinite(x)]
    if not x.size:
        return {"n": 0}
    q = np.quantile(x, [0.05, 0.5, 0.95])
    return {"n": int(x.size), "mean": float(x.mean()), "std": float(x.std(ddof=1)) if x.size > 1 else 0.0,
            "min": float(x.min()), "p05": float(q[0]), "median": float(q[1]), "p95": float(q[2]),
            "max": float(x.max())}


def _drawn_columns(df) -> list[str]:
    cols = [c for c in df.columns if c.startswith("factor_")]
    cols += [c for c in df.columns if c.startswith("fault") and c.split("_", 1)[-1] in
             ("active", "value", "onset", "end")]
    return cols


def _logistic(X: np.ndarray, y: np.ndarray, ridge: float = 1.0) -> np.ndarray:
    """Coefficients of a lightly L2-regularised logistic regression on standardised X."""
    from scipy.optimize import minimize

    n, k = X.shape
    A = np.hstack([np.ones((n, 1)), X])

    def f(b):
        z = A @ b
        loss = np.sum(np.logaddexp(0.0, z) - y * z) + 0.5 * ridge * np.sum(b[1:] ** 2)
        p = 0.5 * (1 + np.tanh(0.5 * z))
        g = A.T @ (p - y)
        g[1:] += ridge * b[1:]
        return loss, g

    res = minimize(f, np.zeros(k + 1), jac=True, method="L-BFGS-B")
    return res.x[1:]


def sensitivity(df, success, columns: Sequence[str]) -> list[dict]:
    """Failure vs each drawn quantity: point-biserial correlation (with p-value) and the
    logistic-regression coefficient per standard deviation; sorted by |correlation|."""
    from scipy import stats

    fail = (~np.asarray(success, bool)).astype(float)
    if fail.size < 3 or fail.min() == fail.max():
        return []
    rows, used = [], []
    for c in columns:
        x = df[c].to_numpy(dtype=float)
        if not np.all(np.isfinite(x)) or np.ptp(x) == 0:
            continue
        r, p = stats.pointbiserialr(fail, x)
        rows.append({"parameter": c, "correlation": float(r), "p_value": float(p)})
        used.append(c)
    if rows:
        X = np.column_stack([df[c].to_numpy(dtype=float) for c in used])
        X = (X - X.mean(axis=0)) / X.std(axis=0)
        coef = _logistic(X, fail)
        for row, b in zip(rows, coef):
            row["logit_coef_per_sd"] = float(b)
    rows.sort(key=lambda r: -abs(r["correlation"]))
    return rows



#: Columns of the rate rule in :func:`classify`.
RATE_COLUMNS = ("elevator_rate_limit_dps", "elevator_cmd_rate_rms_dps", "elevator_rate_excess_fraction")


def analysis_columns(columns: Sequence[str]) -> list[str]:
    """The columns (of ``columns``, in their order) that :func:`analyse` reads."""
    need = {"run", "controller", "status", "reason", "t_end", "faults", "max_abs_velocity_error",
            "max_abs_altitude_error", "elevator_effort_rms_deg", *DISTRIBUTION_METRICS,
            *RATE_COLUMNS}
    drawn = set(_drawn_columns(_Columns(columns)))
    return [c for c in columns if c in need or c in drawn]


class _Columns:
    """Just the ``columns`` attribute of a frame (for :func:`_drawn_columns`)."""

    def __init__(self, columns):
        self.columns = list(columns)


def analyse(df, campaign: Campaign) -> dict:
    """The campaign summary (JSON-ready) from its results table."""
    runs = df["run"].to_numpy() if len(df) else np.array([], dtype="int64")
    return _summary(campaign, runs, lambda name: df[(df["controller"] == name).to_numpy()])


def analyse_stored(out, campaign: Campaign, merged=None) -> dict:
    """:func:`analyse` of the runs stored in folder ``out``, read lazily: the run column,
    then one controller at a time with only the columns the analysis uses (from the merged
    table ``merged`` when :func:`~hyperftc.experiments.campaign.storage.write_results` has
    just written it, else from the parts)."""
    from hyperftc.experiments.campaign.storage import part_schema, read_columns

    cols = analysis_columns(part_schema(out))
    if not cols:
        return _summary(campaign, np.array([], dtype="int64"), None)
    runs = read_columns(out, ["run"], merged=merged)["run"].to_numpy()
    return _summary(campaign, runs,
                    lambda name: read_columns(out, cols, controller=name, merged=merged))


def _summary(campaign: Campaign, runs: np.ndarray, group) -> dict:
    """The summary from the run column of every row and ``group(controller)``, the rows
    of one controller (sorted by run)."""
    import pandas as pd

    crit = campaign.criteria
    out: dict = {"name": campaign.name, "scenario": campaign.scenario, "runs": campaign.runs,
                 "runs_done": int(np.unique(runs).size),
                 "controller_names": list(campaign.controllers), "seed": campaign.seed,
                 "duration": campaign.duration, "dt": campaign.dt,
                 "settling_time": campaign.settling_time,
                 "criteria": dataclasses.asdict(crit), "description": campaign.describe(),
                 "uncertain_parameters": list(campaign.uncertain_parameters)}
    ctrl: dict = {}
    out["controllers"] = ctrl
    out["sensitivity"] = {}
    out["worst_runs"] = {}
    if not runs.size:
        return out
    outcomes, errors = [], []
    for name in campaign.controllers:
        g = group(name)
        s = classify(g, crit).to_numpy()
        drawn = _drawn_columns(g)
        outcomes.append(pd.DataFrame({"run": g["run"].to_numpy(), "controller": name, "_s": s}))
        e = g[(g["status"] == "error").to_numpy()]
        errors.append(pd.DataFrame({"run": e["run"].to_numpy(), "reason": e["reason"].to_numpy()}))
        n, k = int(len(g)), int(s.sum())
        lo, hi = wilson_interval(k, n)
        statuses = g["status"].value_counts().to_dict()
        ctrl[name] = {"n": n, "successes": k, "success_rate": k / n if n else math.nan,
                      "ci_low": lo, "ci_high": hi, "confidence": 0.95,
                      "status_counts": {str(a): int(b) for a, b in statuses.items()},
                      "metrics": {m: _stats(g[m].to_numpy(dtype=float)) for m in DISTRIBUTION_METRICS
                                  if m in g}}
        out["sensitivity"][name] = sensitivity(g.reset_index(drop=True), s, drawn)
        sev = _severity(g, crit)
        status = g["status"].to_numpy()
        since = g["t_end"].to_numpy(dtype=float) - _first_onset(g)
        # diverged runs first, soonest after the fault first; then completed runs by their
        # largest error relative to its threshold; runs that could not start are listed apart
        rank = np.where(status == "diverged", 0, np.where(status == "ok", 1, 2))
        order = np.lexsort((-np.nan_to_num(sev, posinf=1e300), np.where(rank == 0, since, 0.0), rank))
        order = [i for i in order if rank[i] < 2]
        ctrl[name]["error_runs"] = [int(r) for r in g["run"][status == "error"]][:50]
        worst = []
        for i in order[:campaign.worst_runs]:
            row = g.iloc[int(i)]
            run = int(row["run"])
            factors = {c[len("factor_"):]: float(row[c]) for c in g.columns if c.startswith("factor_")}
            worst.append({
                "run": run, "controller": name, "status": row["status"], "reason": row["reason"],
                "success": bool(s[int(i)]), "t_end": float(row["t_end"]),
                "severity": float(sev[int(i)]),
                "time_after_fault": float(since[int(i)]),
                "max_abs_velocity_error": float(row["max_abs_velocity_error"]),
                "max_abs_altitude_error": float(row["max_abs_altitude_error"]),
                "elevator_effort_rms_deg": float(row["elevator_effort_rms_deg"]),
                "faults": row["faults"], "factors": factors,
                "drawn": {c: row[c] for c in drawn if not c.startswith("factor_")},
                "command": campaign_command(campaign, run, name)})
        out["worst_runs"][name] = worst
    # paired comparison (same draws)
    paired = []
    piv = pd.concat(outcomes, ignore_index=True).pivot_table(index="run", columns="controller",
                                                             values="_s", aggfunc="first")
    names = [c for c in campaign.controllers if c in piv.columns]
    from scipy.stats import binomtest

    for i, a in enumerate(names):
        for b in names[i + 1:]:
            both = piv[[a, b]].dropna().astype(bool)
            sa, sb = both[a].to_numpy(), both[b].to_numpy()
            only_a, only_b = int(np.sum(sa & ~sb)), int(np.sum(~sa & sb))
            disc = only_a + only_b
            paired.append({"a": a, "b": b, "runs": int(len(both)), "both_succeed": int(np.sum(sa & sb)),
                           f"only_{a}": only_a, f"only_{b}": only_b,
                           "neither": int(np.sum(~sa & ~sb)),
                           "mcnemar_p": float(binomtest(min(only_a, only_b), disc, 0.5).pvalue)
                           if disc else 1.0})
    out["paired"] = paired
    # a run that cannot be flown: once, with the first controller's reason (table order)
    err = pd.concat(errors, ignore_index=True).sort_values("run", kind="stable").drop_duplicates("run")
    out["errors"] = [{"run": int(r), "reason": str(m)} for r, m in zip(err["run"], err["reason"])][:50]
    out["error_runs_total"] = int(len(err))
    return out


def _first_onset(g) -> np.ndarray:
    """Onset of each run's first active fault (0 without a fault)."""
    onset = np.full(len(g), np.inf)
    for c in g.columns:
        if c.startswith("fault") and c.endswith("_onset"):
            act = g[c[:-len("onset")] + "active"].to_numpy(dtype=bool)
            onset = np.where(act, np.fmin(onset, g[c].to_numpy(dtype=float)), onset)
    return np.where(np.isfinite(onset), onset, 0.0)

