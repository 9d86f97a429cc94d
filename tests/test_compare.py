"""The benchmark table (``hyperftc.experiments.compare``, ``hyperftc compare``).

| check | what it verifies |
|---|---|
| keys | every row carries the largest tolerated loss per scenario, the delay margin, the elevator rate rms, the nominal errors and the Monte Carlo success; tuned rows carry their budget |
| same cases | the table's sweep column equals a sweep run directly with the same settings |
| resolution | the table's refined loss equals the largest tolerated loss of a sweep flown directly on the fine grid; the coarse grid's answer is kept beside it |
| the winner | the sentence names the row with the largest tolerated loss |
| ceilings | every row carries the shipped dynamic ceiling of its conditions (none where none is shipped) and the fraction of it reached |
| CLI | unknown controllers are refused with one line before any run |
"""

from __future__ import annotations

from hyperftc.experiments.compare import CompareSettings, compare
from hyperftc.experiments.sweep import run_sweep

SMALL = CompareSettings(losses="0:0.4:0.2", refine=0.1, duration=100.0, onset=30.0,
                        delay_max=0.1, delay_tol=0.01, mc_runs=2, mc_duration=60.0)


def test_compare_table(tmp_path):
    res = compare("ideal", ["pid", "pid-tuned"], SMALL, workers=1)
    rows = res["controllers"]
    assert set(rows) == {"pid", "pid-tuned"}
    for r in rows.values():
        assert set(r["max_tolerated_loss"]) == {"cruise", "maneuver"}
        assert r["time_delay_margin_s"] is None or 0 <= r["time_delay_margin_s"] <= 0.1
        assert r["elevator_rate_rms_dps"] >= 0
        assert r["nominal"]["cruise"]["status"] == "ok"
        assert r["monte_carlo"]["runs"] == 2
        # no ceiling is shipped for a 30 s onset: the columns say so rather than guess
        assert r["dynamic_ceiling"] == {"cruise": None, "maneuver": None}
        assert r["fraction_of_dynamic_ceiling"] == {"cruise": None, "maneuver": None}
    assert rows["pid-tuned"]["tuning"]["budget"] == 100
    assert "tuning" not in rows["pid"]
    sw = run_sweep("cruise", ["pid"], "0:0.4:0.2", 30.0, 100.0, workers=1, progress=False,
                   ceiling=False)
    fine = run_sweep("cruise", ["pid"], "0:0.4:0.1", 30.0, 100.0, workers=1, progress=False,
                     ceiling=False)
    assert rows["pid"]["max_tolerated_loss_grid"]["cruise"] == sw["controllers"]["pid"]["max_tolerated_loss"]
    assert rows["pid"]["max_tolerated_loss"]["cruise"] == fine["controllers"]["pid"]["max_tolerated_loss"]
    assert res["settings"]["refine"] == 0.1
    w = res["winner"]["cruise"]
    best = max(rows, key=lambda n: rows[n]["max_tolerated_loss"]["cruise"] or -1)
    assert rows[w["controller"]]["max_tolerated_loss"]["cruise"] == rows[best]["max_tolerated_loss"]["cruise"]
    assert w["controller"] in w["sentence"]


def test_compare_cli_refuses_unknown(capsys):
    from hyperftc.cli.main import main

    assert main(["compare", "--controller", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown controller" in err[0]


def test_refinement_brackets():
    """The lattice a refinement bisects: one grid step below the largest tolerated grid loss
    to the next grid loss, at the fine step; nothing when nothing is tolerated."""
    import pytest

    from hyperftc.errors import ConfigError
    from hyperftc.experiments.sweep import bracket, check_refine, loss_grid

    grid = loss_grid("0:0.6:0.05")
    assert bracket(grid, 0.35, 0.01) == [round(0.30 + 0.01 * k, 2) for k in range(11)]
    assert bracket(grid, 0.35, 0.025) == [0.3, 0.325, 0.35, 0.375, 0.4]
    assert bracket(grid, 0.35, 0.03) == [0.3, 0.33, 0.36, 0.39, 0.4]  # ends on the next grid loss
    assert bracket(grid, None, 0.01) == []
    assert bracket(grid, 0.6, 0.05) == [0.55, 0.6]  # the grid's top: the lattice ends at it
    assert bracket(grid, 0.0, 0.01) == [0.0, 0.01, 0.02, 0.03, 0.04, 0.05]
    assert check_refine(0) is None and check_refine(None) is None
    for bad in (-0.01, 0.6, float("nan"), True):
        with pytest.raises(ConfigError, match="refinement step"):
            check_refine(bad)
    for bad in (0, 101, 2.5, True):
        with pytest.raises(ConfigError, match="replicates"):
            check_refine(0.01, bad)


def test_compare_and_sweep_cli_refuse_a_bad_refinement(capsys):
    from hyperftc.cli.main import main

    for argv in (["compare", "--refine", "-0.01"], ["sweep", "--refine", "0.7"],
                 ["sweep", "--refine", "nan"]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and ("refine" in err[0]), err


def test_dynamic_ceilings_are_the_shipped_ones():
    """compare's ceiling column is the shipped entry of exactly its conditions: a preset with
    an override has none."""
    from hyperftc.conditions import as_conditions
    from hyperftc.experiments.ceilings import load
    from hyperftc.experiments.compare import dynamic_ceilings

    got = dynamic_ceilings("realistic", 50.0)
    want = {e["scenario"]: e["dynamic_ceiling"] for e in load()
            if e["conditions"] == "realistic" and e["onset"] == 50.0 and e["latency"] == 0.0}
    assert got == want and None not in got.values()
    changed = as_conditions("realistic").replace(**{"delay.elevator": 0.03})
    assert dynamic_ceilings(changed, 50.0) == {"cruise": None, "maneuver": None}


def test_one_monte_carlo_setting():
    """compare's default, the report's and the README's Monte Carlo column count the same
    runs, and the README's header says how many."""
    from pathlib import Path

    from hyperftc.cli.main import build_parser
    from hyperftc.experiments.compare import MC_RUNS
    from hyperftc.experiments.realistic import RealisticSettings

    assert CompareSettings().mc_runs == MC_RUNS == RealisticSettings().mc_runs
    assert build_parser().parse_args(["compare"]).mc_runs == MC_RUNS
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert f"Monte Carlo success ({MC_RUNS} runs)" in readme


def _rows(losses, margins=None, rates=None):
    return {n: {"max_tolerated_loss": {"cruise": v, "maneuver": v},
                "time_delay_margin_s": (margins or {}).get(n),
                "elevator_rate_rms_dps": (rates or {}).get(n, 10.0)} for n, v in losses.items()}


def test_winner_calls_a_tie_a_tie():
    from hyperftc.experiments.compare import winner

    w = winner(_rows({"indi": 0.45, "l1-paper": 0.45, "l1": 0.4},
                     {"indi": 0.06, "l1-paper": 0.035}), "cruise", "ideal", 0.51, 0.52)
    assert w["controller"] == "indi" and w["tied"] == ["indi", "l1-paper"]
    assert "indi and l1-paper tie for the largest loss (0.45; next l1, 0.40; dynamic ceiling 0.51" \
        in w["sentence"]
    assert "Of indi and l1-paper, indi has the larger delay margin (0.060 s; next l1-paper, 0.035 s)" \
        in w["sentence"]
    # equal margins too: the lower elevator rate decides, and the sentence says so
    w = winner(_rows({"a": 0.3, "b": 0.3}, {"a": 0.02, "b": 0.02}, {"a": 15.0, "b": 12.0}),
               "cruise", "realistic")
    assert w["controller"] == "b" and "b moves the elevator least (12.0 deg/s rms" in w["sentence"]
    one = winner(_rows({"a": 0.35, "b": 0.3}), "cruise", "realistic")
    assert one["tied"] == [] and "a tolerates the largest loss (0.35; next b, 0.30)" in one["sentence"]
    none = winner(_rows({"a": None, "b": None}), "cruise", "realistic")
    assert "none of a and b tolerates a loss" in none["sentence"] and "None" not in none["sentence"]


def test_refined_loss_holds_in_every_noise_realisation():
    """Under noise the refined loss is held in each realisation and the next loss of the
    lattice is lost in at least one; checked by flying them again through ``simulate`` with
    the sweep's recorded seeds (an independent path), PID in short level-flight runs."""
    import hyperftc
    from hyperftc.conditions import as_conditions
    from hyperftc.simulation.criteria import judge

    kw = dict(duration=60.0, settling_time=40.0)
    res = run_sweep("cruise", ["pid"], "0:0.4:0.1", 20.0, 60.0, workers=1, progress=False,
                    ceiling=False, conditions="realistic", refine=0.02, replicates=2)
    row = res["controllers"]["pid"]
    seeds = res["refine"]["seeds"]
    assert res["refine"]["realisations"] == 2 and len(set(seeds)) == 2
    best = row["max_tolerated_loss_refined"]
    assert best is not None and row["refined"]["probes"]
    cond = as_conditions("realistic")

    def held(n, seed):
        f = [f"loss:elevator:{n:.6g}@20"] if n > 0 else []
        ds = hyperftc.simulate("cruise", "pid", f, conditions=cond, seed=seed, **kw)
        return judge(ds.hyperftc.metrics) == "tolerated"

    for p in row["refined"]["probes"]:
        assert p["held"] == all(held(p["loss"], s) for s in seeds)
    if best in [p["loss"] for p in row["refined"]["probes"]]:
        assert all(held(best, s) for s in seeds)
    # the next lattice loss: a probe that failed, or the next grid loss (lost in the grid's run)
    assert not all(held(round(best + 0.02, 10), s) for s in seeds)
