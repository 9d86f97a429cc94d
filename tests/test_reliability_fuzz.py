"""Reliability, second round (issue 23): generated damaged files, wrong types and bad stage
inputs on every command are refused in one line before anything is printed or run; damaged
run stores are refused; writes survive a full disk whole or not at all and never follow a
symbolic link; ``reproduce --max-runs`` covers the whole study.

Almost every case is refused before any run (a sentinel fails the test if the compiled
loop or a worker pool is started), so the generated cases are cheap.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hyperftc.cli.main import main

REPO = Path(__file__).resolve().parents[1]
from fuzzing import fuzz  # noqa: E402 - the shared settings (tests/fuzzing.py)


class RunStarted(BaseException):
    """Raised by the sentinel when a case that must be refused starts a run (not an
    Exception, so the CLI's safety net cannot swallow it)."""


@pytest.fixture
def no_runs(monkeypatch):
    """Fail the test if the compiled loop runs or a worker pool starts."""
    from hyperftc.simulation import batch, executor, loop

    def started(*a, **k):
        raise RunStarted("a run started before the input was refused")

    monkeypatch.setattr(loop, "run_closed_loop", started)
    monkeypatch.setattr(executor, "run_pool", started)
    monkeypatch.setattr(batch, "run_pool", started)


@pytest.fixture
def work(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _run(argv, capsys) -> tuple[int, str, str]:
    rc = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _refused(argv, capsys, *, contains: str | None = None) -> str:
    """``argv`` exits 2 with exactly one line on stderr (nothing else printed), no
    traceback, no internal error."""
    rc, out, err = _run(argv, capsys)
    assert rc == 2, (argv, rc, err)
    assert err.count("\n") == 1 and err.startswith("hyperftc: error: "), (argv, err)
    assert "Traceback" not in err and "internal error" not in err, (argv, err)
    assert out == "", (argv, out)
    if contains is not None:
        assert contains in err, (argv, err)
    return err


def _tree(root: Path) -> set:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


# ------------------------------------------------------------------ 1. files the tool reads
def _campaign_with_preset(path: str) -> str:
    Path("camp.toml").write_text(f'[campaign]\nname = "c"\nruns = 2\nduration = 2\n'
                                 f'[conditions]\npreset = {json.dumps(path)}\n')
    return "camp.toml"


def _store_for(path: str) -> str:
    shutil.copyfile(path, "tuned.toml.runs.jsonl")
    return "tuned.toml"


def _manifest_at(path: str) -> str:
    os.makedirs("camp", exist_ok=True)
    shutil.copyfile(path, "camp/manifest.json")
    return "camp"


#: every way a command reads a file the user names: F -> argv
READERS = {
    "simulate --conditions": lambda f: ["simulate", "--duration", "1", "--conditions", f],
    "sweep --conditions": lambda f: ["sweep", "--loss", "0", "--workers", "1", "--conditions", f],
    "reproduce --conditions": lambda f: ["reproduce", "--out", "rep", "--conditions", f],
    "compare --conditions": lambda f: ["compare", "--workers", "1", "--conditions", f],
    "margins --conditions": lambda f: ["margins", "--workers", "1", "--conditions", f],
    "margins --linear-only --conditions": lambda f: ["margins", "--linear-only", "--conditions", f],
    "montecarlo --conditions": lambda f: ["montecarlo", "quick", "--out", "mc", "--workers", "1",
                                          "--conditions", f],
    "montecarlo [conditions] preset": lambda f: ["montecarlo", _campaign_with_preset(f), "--out",
                                                 "mc", "--workers", "1"],
    "montecarlo CONFIG": lambda f: ["montecarlo", f, "--out", "mc", "--workers", "1"],
    "montecarlo --resume manifest": lambda f: ["montecarlo", "--resume", _manifest_at(f)],
    "tune --conditions": lambda f: ["tune", "pid", "--out", "t.toml", "--duration", "40",
                                    "--budget", "5", "--workers", "1", "--conditions", f],
    "tune run store": lambda f: ["tune", "pid", "--out", _store_for(f), "--duration", "40",
                                 "--budget", "5", "--workers", "1"],
    "simulate --vehicle": lambda f: ["simulate", "--duration", "1", "--vehicle", f],
    "trim --vehicle": lambda f: ["trim", "--vehicle", f],
    "simulate --controller-config": lambda f: ["simulate", "--duration", "1",
                                               "--controller-config", f],
    "simulate --scenario CSV": lambda f: ["simulate", "--duration", "1", "--scenario", _csv(f)],
}


def _csv(path: str) -> str:
    try:
        is_file = Path(path).is_file()
    except OSError:  # a name too long for the file system: the command must refuse it
        is_file = False
    if not is_file:
        return path + ".csv"
    shutil.copyfile(path, "table.csv")
    return "table.csv"
_NEED_FILE = {"montecarlo --resume manifest", "tune run store"}

#: bytes that are never a valid file of any kind: not UTF-8, or UTF-8 that is not TOML/JSON
_damaged = st.one_of(
    st.binary(max_size=200).map(lambda b: b"\xff" + b),  # never UTF-8
    st.binary(min_size=1, max_size=200).map(lambda b: b + b"\x80\n"),
    st.text(max_size=80).map(lambda t: ("[[[\x00 = " + t).encode()),  # UTF-8, malformed
)


@fuzz(45)
@given(reader=st.sampled_from(sorted(READERS)), data=_damaged)
def test_damaged_files_are_one_line_before_any_run(reader, data, work, capsys, no_runs):
    f = work / "input.toml"
    f.write_bytes(data)
    before = _tree(work)
    argv = READERS[reader](str(f.name))
    _refused(argv, capsys)
    created = _tree(work) - before - {"camp.toml", "tuned.toml.runs.jsonl", "camp",
                                      "camp/manifest.json", "table.csv"}
    assert not created, (reader, created)  # nothing written


@fuzz(20)
@given(reader=st.sampled_from(sorted(set(READERS) - _NEED_FILE)),
       name=st.sampled_from(["x" * 300, "x" * 5000, "a/" * 2100, "nosuch", "", " ", "dir"]))
def test_bad_file_names_are_one_line(reader, name, work, capsys, no_runs):
    (work / "dir").mkdir(exist_ok=True)
    argv = READERS[reader](name)
    if reader == "montecarlo CONFIG" and name in ("", " "):
        return  # no campaign given: a different error path, covered by test_cli_fuzz
    _refused(argv, capsys)


@fuzz(15)
@given(data=_damaged)
def test_damaged_result_files_are_one_data_error(data, tmp_path):
    """The results the API reads back: a netCDF result and a campaign's parts."""
    from hyperftc.errors import DataError
    from hyperftc.simulation.simulate import load

    f = tmp_path / "run.nc"
    f.write_bytes(b"\x89HDF\r\n\x1a\n" + data)  # even with the HDF5 signature
    with pytest.raises(DataError, match="run.nc"):
        load(f)


def test_damaged_campaign_part_is_one_data_error(tmp_path):
    from hyperftc.errors import DataError
    from hyperftc.experiments.campaign.storage import iter_parts

    out = tmp_path / "camp"
    (out / "parts").mkdir(parents=True)
    (out / "manifest.json").write_text(json.dumps(
        {"format": 2, "config": {"campaign": {"controllers": ["pid"]}}}))
    (out / "parts" / "part-0000000-0000002.parquet").write_bytes(b"PAR1" + bytes(range(200)))
    with pytest.raises(DataError, match="damaged"):
        list(iter_parts(out))


# ------------------------------------------------------------------ 4. types and bounds
_wrong_toml = st.sampled_from(["true", "false", '"ab"', "[1, 2, 3]", "{ a = 1 }", "nan", "inf",
                               "-inf", "1e400", "[]"])


def _condition_keys() -> list[str]:
    from hyperftc.conditions import Conditions

    d = Conditions().as_dict()
    keys = []
    for k, v in d.items():
        if isinstance(v, dict):
            keys += [f"{k}.{s}" for s in v if not isinstance(v[s], dict)]
        else:
            keys.append(k)
    return keys + ["sensors.noise.Q", "sensors.bias.h", "model_errors.CD_0"]


@fuzz(40)
@given(key=st.sampled_from(_condition_keys()), value=_wrong_toml)
def test_every_condition_key_with_wrong_types(key, value, work, capsys, no_runs):
    if key in ("name", "description") and value.startswith('"'):
        return  # a string is right there
    if key == "sensors.elastic_measured" and value in ("true", "false"):
        return  # and a bool there
    _refused(["simulate", "--duration", "1", "--condition", f"{key}={value}"], capsys)
    _refused(["sweep", "--loss", "0", "--workers", "1", "--condition", f"{key}={value}"], capsys)


def _controller_keys() -> list[tuple[str, str]]:
    from hyperftc.controllers.registry import controller_class

    out = []
    for name in ("pid", "indi", "mrac", "l1"):
        cls = controller_class(name)
        for f in dataclasses.fields(cls):
            default = getattr(cls, f.name, None)
            if dataclasses.is_dataclass(default):
                out += [(name, f"{f.name}.{g.name}") for g in dataclasses.fields(default)
                        if not isinstance(getattr(default, g.name), str)]
            elif not isinstance(default, str):
                out.append((name, f.name))
    return out


_wrong_json = st.sampled_from([True, False, "ab", [1, 2, 3, 4, 5], {"a": 1}, None, [True, 1]])


@fuzz(50)
@given(key=st.sampled_from(_controller_keys()), value=_wrong_json)
def test_every_controller_key_with_wrong_types(key, value, work, capsys, no_runs):
    name, path = key
    head, _, leaf = path.partition(".")
    cfg = {head: {leaf: value}} if leaf else {head: value}
    _refused(["simulate", "--duration", "1", "--controller", name, "--controller-config",
              json.dumps(cfg)], capsys)


_CAMPAIGN_KEYS = ["name", "scenario", "controllers", "runs", "seed", "duration", "dt",
                  "settling_time", "chunk_size", "hf_metrics", "kind", "worst_runs"]
_SECTIONS = ["uncertainty", "fault", "noise", "criteria", "options", "conditions"]


#: right for one key only (every other pair of key and value below is wrong)
_CAMPAIGN_RIGHT = {("campaign", "hf_metrics", "true"), ("campaign", "name", '"x"')}


@fuzz(40)
@given(where=st.sampled_from([("campaign", k) for k in _CAMPAIGN_KEYS]
                             + [(s, None) for s in _SECTIONS]
                             + [("conditions", "preset"), ("conditions", "overrides"),
                                ("criteria", "max_velocity_error"), ("noise", "Q"),
                                ("options", "n_sub")]),
       value=st.sampled_from(["true", "-1", "1e400", "nan", '"x"', "[1, 2]", "{ a = 1 }",
                              '"../escaped"', '"' + "n" * 300 + '"']))
def test_every_campaign_key_with_wrong_types(where, value, work, capsys, no_runs):
    section, key = where
    if (section, key, value) in _CAMPAIGN_RIGHT:
        return
    head = "[campaign]\nruns = 2\nduration = 2\n"
    if section == "campaign":
        body = "[campaign]\n" + "".join(f"{k} = 2\n" for k in ("runs", "duration") if k != key) \
            + f"{key} = {value}\n"
    elif key is None:
        body = f"{section} = {value}\n" + head
    else:
        body = head + f"[{section}]\n{key} = {value}\n"
    (work / "c.toml").write_text(body)
    before = _tree(work)
    _refused(["montecarlo", "c.toml", "--out", "mc", "--workers", "1"], capsys)
    assert _tree(work) == before


# ------------------------------------------------------------------ 2/3. validation before work
STAGE = [
    # 3: margins checks every stage's input, linear-only too
    ["margins", "--linear-only", "--conditions", "nosuch"],
    ["margins", "--linear-only", "--duration", "30.005"],
    ["margins", "--linear-only", "--duration", "-5"],
    ["margins", "--duration", "30.005", "--workers", "1"],
    ["margins", "--linear-only", "--delay-max", "1e9"],
    ["margins", "--velocity-tol", "0", "--workers", "1"],
    ["margins", "--linear-only", "--conditions", "realistic", "--delay-max", "9.99"],
    # 3: sweeps check the conditions' delays and the extra faults against the run
    ["sweep", "--condition", "delay.elevator=0.015", "--workers", "1"],
    ["sweep", "--fault", "stuck:h@200", "--duration", "20", "--onset", "5", "--settle", "5",
     "--workers", "1"],
    ["sweep", "--rate-excess-fraction", "2", "--workers", "1"],
    ["sweep", "--rate-excess-fraction", "-0.1", "--workers", "1"],
    ["sweep", "--velocity-tol", "0", "--workers", "1"],
    ["sweep", "--altitude-tol", "0", "--workers", "1"],
    ["sweep", "--rate-rms-ratio", "0", "--workers", "1"],
    # 3: nothing printed before the error
    ["tune", "nosuch", "--out", "t.toml"],
    ["tune", "pid", "--out", "t.toml", "--conditions", "nosuch"],
    ["tune", "pid", "--out", "t.toml", "--duration", "30.005"],
    ["tune", "pid", "--out", "t.toml", "--duration", "15"],
    ["tune", "pid", "--out", "t.toml", "--popsize", "100000"],
    ["compare", "--conditions", "nosuch"],
    ["compare", "--controller", "nosuch"],
    ["compare", "--mc-runs", "1000000"],
    ["reproduce", "--out", "rep", "--condition", "delay.elevator=0.015"],
    ["reproduce", "--out", "rep", "--condition", "delay.elevator=1e9"],
    ["montecarlo", "boundary", "--scheduler", "tcp://127.0.0.1:1"],
    ["montecarlo", "boundary", "--name", "../escaped"],
    ["montecarlo", "boundary", "--name", "a/b"],
    ["montecarlo", "quick", "--out", "mc", "--max-velocity-error", "0"],
    # 4: types and bounds
    ["simulate", "--duration", "1", "--fault", "float:PHI:3@1"],
    ["simulate", "--duration", "1", "--fault", "float:ELEVATOR:3@1"],
    ["simulate", "--duration", "1", "--condition", "delay.elevator=1e9"],
    ["simulate", "--duration", "1", "--condition", "delay.elevator=0.0100000001"],
    ["simulate", "--duration", "1", "--controller", "mrac", "--controller-config",
     '{"velocity": {"K": true}}'],
    ["simulate", "--duration", "1", "--controller", "indi", "--controller-config", '{"K_V": true}'],
    ["simulate", "--duration", "1", "--controller", "indi", "--controller-config",
     '{"filter_order": true}'],
    ["simulate", "--duration", "1", "--controller", "mrac", "--controller-config",
     '{"pitch": {"k_bounds": [0.5, 2, 3]}}'],
    ["simulate", "--duration", "1", "--controller", "mrac", "--controller-config",
     '{"pitch": {"k_bounds": "ab"}}'],
    ["simulate", "--duration", "1", "--n-sub", "100000"],
    # 5: two outputs on one path
    ["simulate", "--duration", "1", "--out", "x.nc", "--plot", "x.nc"],
    ["simulate", "--duration", "1", "--out", "x.nc", "--plot", "./x.nc"],
    # 6: the cap covers the whole study
    ["reproduce", "--out", "rep", "--max-runs", "200"],
    ["reproduce", "--out", "rep", "--max-runs", "1600"],
]


@pytest.mark.parametrize("argv", STAGE, ids=[" ".join(a)[:70] for a in STAGE])
def test_every_stage_is_checked_before_anything(argv, work, capsys, no_runs):
    before = _tree(work)
    _refused(argv, capsys)
    assert _tree(work) == before  # nothing written (no folder, no store)
    assert not (work / "results").exists() and not (work.parent / "escaped").exists()


@fuzz(25)
@given(cmd=st.sampled_from(["sweep", "reproduce", "margins", "tune", "compare"]),
       key=st.sampled_from(["delay.elevator", "delay.phi"]),
       value=st.one_of(st.floats(0.0001, 0.0999).filter(lambda v: abs(v * 100 - round(v * 100)) > 1e-6),
                       st.sampled_from([1e9, 10.5, -0.01, 1e308])))
def test_generated_stage_inputs_refused_before_any_run(cmd, key, value, work, capsys, no_runs):
    cond = ["--condition", f"{key}={value!r}"]
    argv = {"sweep": ["sweep", "--workers", "1", *cond],
            "reproduce": ["reproduce", "--out", "rep", *cond],
            "margins": ["margins", "--workers", "1", "--delay-tol", "0.01", *cond],
            "tune": ["tune", "pid", "--out", "t.toml", "--conditions", "c.toml"],
            "compare": ["compare", "--conditions", "c.toml"]}[cmd]
    (work / "c.toml").write_text(f"[delay]\n{key.split('.')[1]} = {value!r}\n")
    _refused(argv, capsys)


def test_onset_exponent_is_an_onset_not_an_end():
    from hyperftc.cli.montecarlo import parse_fault_option
    from hyperftc.faults.models import parse_fault

    f = parse_fault("bias:Q:0.002@1e-320")
    assert f.onset == 1e-320 and f.end is None
    assert parse_fault(f.spec()) == f
    f = parse_fault("drift:V:0.5@1e-5-2e-3")
    assert (f.onset, f.end) == (1e-5, 2e-3)
    assert parse_fault_option("bias:Q:1@1e-320") == {"kind": "bias", "channel": "Q", "value": 1.0,
                                                     "onset": 1e-320}


def test_zero_tolerance_rule_is_one(capsys):
    from hyperftc.errors import ConfigError
    from hyperftc.experiments.campaign import Campaign
    from hyperftc.simulation.criteria import Criteria

    for kw in ({"V_tol": 0}, {"h_tol": 0.0}, {"rate_rms_ratio": 0}, {"V_tol": True},
               {"rate_excess_fraction": 1.5}, {"settle": -1}):
        with pytest.raises(ConfigError):
            Criteria(**kw)
    with pytest.raises(ConfigError):
        Campaign.from_dict({"campaign": {"runs": 2, "duration": 2},
                            "criteria": {"max_velocity_error": 0}})


def test_worker_error_comes_out_as_its_own_line(monkeypatch):
    """An error raised while a generation is flown (here a TypeError, which scipy would
    turn into "The map-like callable must be of the form f(func, iterable)") reaches the
    caller as itself."""
    from hyperftc.experiments import tuning

    def broken(*a, **k):
        raise TypeError("a bad stored metric")

    monkeypatch.setattr(tuning, "evaluate", broken)
    problem = tuning.TuningProblem("pid", duration=40.0, budget=5)
    with pytest.raises(TypeError, match="a bad stored metric"):
        tuning.tune(problem, workers=1)


def test_delay_message_names_the_digits():
    from hyperftc.conditions import Conditions
    from hyperftc.errors import ConfigError

    with pytest.raises(ConfigError, match=r"0\.0100000001 s is not a multiple"):
        Conditions().replace(**{"delay.elevator": 0.0100000001}).delay_steps(0.01)
    with pytest.raises(ConfigError, match="longer than 10 s"):
        Conditions().replace(**{"delay.elevator": 1e9})
    with pytest.raises(ConfigError, match="overrides must be a table"):
        from hyperftc.conditions import as_conditions

        as_conditions({"preset": "ideal", "overrides": 5})


# ------------------------------------------------------------------ run stores
def _record(key="k1", **kw):
    rec = {"key": key, "status": "ok", "completed": True, "t_end": 40.0, "reason": "",
           "max_abs_velocity_error": 1.0, "max_abs_altitude_error": 2.0,
           "rms_velocity_error": 0.5, "rms_altitude_error": 1.0, "elevator_rate_rms_dps": 3.0,
           "elevator_cmd_rate_rms_dps": 3.0, "elevator_rate_excess_fraction": 0.0,
           "elevator_rate_limit_dps": 0.0}
    rec.update(kw)
    return rec


DAMAGE = {
    "binary": bytes(range(256)) * 4,
    "key is a list": b'{"key": [1]}\n',
    "only a key": b'{"key": "abc"}\n{"key": "def"}\n',
    "a metric of the wrong type": (json.dumps(_record(t_end="x")) + "\n").encode(),
    "a bool for a number": (json.dumps(_record(max_abs_velocity_error=True)) + "\n").encode(),
    "not an object": b"[1, 2, 3]\n",
    "binary tail": (json.dumps(_record()) + "\n").encode() + b"\xff\xfe\x00garbage",
}


@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_damaged_run_store_is_refused_naming_it(damage, tmp_path):
    from hyperftc.errors import DataError
    from hyperftc.experiments.store import RunStore

    p = tmp_path / "s.jsonl"
    p.write_bytes(DAMAGE[damage])
    with pytest.raises(DataError, match="s.jsonl"):
        RunStore(p)
    assert p.read_bytes() == DAMAGE[damage]  # left as it was


@fuzz(30)
@given(lines=st.lists(st.one_of(
    st.binary(min_size=1, max_size=40).filter(lambda b: b"\n" not in b),
    st.dictionaries(st.sampled_from(["key", "status", "completed", "t_end"]),
                    st.one_of(st.none(), st.booleans(), st.integers(), st.text(max_size=3),
                              st.lists(st.integers(), max_size=2))).map(
        lambda d: json.dumps(d).encode())), min_size=1, max_size=4))
def test_generated_store_damage_is_refused(lines, tmp_path):
    from hyperftc.errors import DataError
    from hyperftc.experiments.store import RunStore, record_problem

    p = tmp_path / "s.jsonl"
    p.write_bytes(b"\n".join(lines) + b"\n")
    ok = []
    for raw in lines:
        try:
            rec = json.loads(raw.decode())
        except (UnicodeDecodeError, ValueError):
            ok.append(raw.strip() == b"")
            continue
        ok.append(record_problem(rec) is None)
    if all(ok):
        RunStore(p)
    else:
        with pytest.raises(DataError):
            RunStore(p)


def test_torn_last_record_is_named_and_skipped(tmp_path, capsys):
    from hyperftc.experiments.store import RunStore

    p = tmp_path / "s.jsonl"
    whole = json.dumps(_record("a")) + "\n"
    p.write_text(whole + json.dumps(_record("b"))[:30])
    s = RunStore(p)
    assert len(s) == 1 and "a" in s
    assert "incomplete" in capsys.readouterr().err
    s.add(_record("c"))  # the torn tail is replaced, whole lines only
    assert p.read_text() == whole + json.dumps(_record("c"), sort_keys=True) + "\n"
    assert len(RunStore(p)) == 2


def _tune(argv_extra, capsys):
    rc, out, err = _run(["tune", "pid", "--duration", "40", "--budget", "5", "--popsize", "1",
                         "--workers", "1", "--seed", "3", *argv_extra], capsys)
    return rc, out, err


def test_tune_refuses_a_damaged_store_and_an_intact_one_changes_nothing(work, capsys):
    rc, _, err = _tune(["--out", "a.toml"], capsys)
    assert rc == 0, err
    first = (work / "a.toml").read_text()
    store = (work / "a.toml.runs.jsonl").read_bytes()
    rc, _, err = _tune(["--out", "a.toml"], capsys)  # every run from the intact store
    assert rc == 0, err
    assert (work / "a.toml").read_text() == first
    assert (work / "a.toml.runs.jsonl").read_bytes() == store  # nothing added
    for damage in ("binary", "key is a list", "only a key"):
        (work / "b.toml.runs.jsonl").write_bytes(DAMAGE[damage])
        _refused(["tune", "pid", "--duration", "40", "--budget", "5", "--workers", "1",
                  "--out", "b.toml"], capsys, contains="b.toml.runs.jsonl")
        assert not (work / "b.toml").exists()
    # a store holding one damaged line among good ones is refused too
    (work / "b.toml.runs.jsonl").write_bytes(store + b'{"key": "x"}\n')
    _refused(["tune", "pid", "--duration", "40", "--budget", "5", "--workers", "1",
              "--out", "b.toml"], capsys, contains="line")


# ------------------------------------------------------------------ 5. writing: symlinks
@pytest.fixture
def victim(tmp_path):
    v = tmp_path / "victim.txt"
    v.write_text("do not touch")
    return v


def _link(tmp_path, name, victim) -> Path:
    p = tmp_path / name
    p.symlink_to(victim)
    return p


def test_atomic_writers_replace_a_link_never_its_target(tmp_path, victim):
    from hyperftc.fileio import atomic_write, atomic_write_bytes, atomic_write_text

    atomic_write_text(_link(tmp_path, "a.json", victim), "new")
    atomic_write_bytes(_link(tmp_path, "b.bin", victim), b"new")
    with atomic_write(_link(tmp_path, "c.parquet", victim)) as tmp:
        Path(tmp).write_text("new")
    assert victim.read_text() == "do not touch"
    for n in ("a.json", "b.bin", "c.parquet"):
        assert not (tmp_path / n).is_symlink() and (tmp_path / n).read_text() == "new"


def test_netcdf_png_toml_and_parquet_writers_do_not_follow_links(tmp_path, victim):
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    import pandas as pd
    import xarray as xr

    from hyperftc.experiments.campaign.storage import write_parquet
    from hyperftc.reports.canvas import done
    from hyperftc.simulation.simulate import save

    save(xr.Dataset({"a": ("t", [1.0, 2.0])}), _link(tmp_path, "r.nc", victim))
    fig = plt.figure()
    done(fig, _link(tmp_path, "f.png", victim))
    plt.close(fig)
    write_parquet(pd.DataFrame({"a": [1, 2]}), _link(tmp_path, "p.parquet", victim))
    assert victim.read_text() == "do not touch"
    assert xr.load_dataset(tmp_path / "r.nc", engine="h5netcdf")["a"].values.tolist() == [1.0, 2.0]
    assert (tmp_path / "f.png").read_bytes()[:4] == b"\x89PNG"


def test_run_store_and_campaign_lock_refuse_links(tmp_path, victim):
    from hyperftc.errors import DataError, HyperftcError
    from hyperftc.experiments.campaign.storage import _Store
    from hyperftc.experiments.store import RunStore

    with pytest.raises(DataError, match="symbolic link"):
        RunStore(_link(tmp_path, "s.jsonl", victim))
    (tmp_path / "camp").mkdir()
    _link(tmp_path / "camp", ".lock", victim)
    store = _Store.__new__(_Store)
    store.out = tmp_path / "camp"
    store._lock_fh = None
    with pytest.raises(HyperftcError):
        store.lock()
    assert victim.read_text() == "do not touch"


def test_tune_store_link_is_refused_on_the_command_line(work, victim, capsys, no_runs):
    (work / "t.toml.runs.jsonl").symlink_to(victim)
    _refused(["tune", "pid", "--out", "t.toml", "--duration", "40", "--workers", "1"], capsys,
             contains="symbolic link")
    assert victim.read_text() == "do not touch"


def test_simulate_outputs_through_links(work, victim, capsys):
    (work / "x.nc").symlink_to(victim)
    (work / "x.png").symlink_to(victim)
    rc, _, err = _run(["simulate", "--duration", "0.2", "--out", "x.nc", "--plot", "x.png"], capsys)
    assert rc == 0, err
    assert victim.read_text() == "do not touch"
    assert not (work / "x.nc").is_symlink() and not (work / "x.png").is_symlink()
    # one path by two names (a linked folder) is refused
    (work / "sub").mkdir()
    (work / "alias").symlink_to(work / "sub")
    _refused(["simulate", "--duration", "0.2", "--out", "sub/y.nc", "--plot", "alias/y.nc"],
             capsys, contains="same file")


# ------------------------------------------------------------------ 5. writing: a full disk
def _can_mount() -> str | None:
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        return "needs root to mount a small tmpfs"
    if shutil.which("mount") is None:
        return "no mount command"
    return None


@pytest.fixture
def full_disk(tmp_path):
    """A 64 KiB tmpfs (a full disk after the first small file); skipped where it cannot be
    mounted, except under CI=true, where it must run."""
    why = _can_mount()
    mnt = tmp_path / "small"
    mnt.mkdir()
    if why is None:
        p = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)],
                           capture_output=True, text=True)
        if p.returncode != 0:
            why = f"cannot mount a tmpfs here: {p.stderr.strip()[:100]}"
    if why is not None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"the full-disk test must run in CI: {why}")
        pytest.skip(why)
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def _cli(argv, cwd) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    return subprocess.run([sys.executable, "-m", "hyperftc.cli.main", *argv], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def test_full_disk_is_one_line_and_leaves_no_torn_file(full_disk, tmp_path):
    from hyperftc.errors import DataError
    from hyperftc.experiments.store import RunStore

    # the netCDF result and the figure: one line, exit 2, no crash, no file left
    p = _cli(["simulate", "--duration", "5", "--out", str(full_disk / "x.nc"),
              "--plot", str(full_disk / "x.png")], tmp_path)
    assert p.returncode == 2, (p.returncode, p.stderr[-500:])
    # the run flies first: on a cold cache its loop's one compile notice comes before the error
    lines = [ln for ln in p.stderr.splitlines() if not ln.startswith("hyperftc: compiling the closed loop")]
    assert len(lines) == 1 and "no space left" in lines[0], p.stderr
    assert os.listdir(full_disk) == []
    # a run store: filled to the last byte, then an append fails whole
    store = RunStore(full_disk / "s.jsonl")
    n = 0
    with pytest.raises(DataError, match="no space left"):
        while True:
            store.add(_record(f"k{n}", reason="x" * 2000))
            n += 1
    data = (full_disk / "s.jsonl").read_bytes()
    assert data.endswith(b"\n") and data.count(b"\n") == n  # whole records only
    assert len(RunStore(full_disk / "s.jsonl")) == n
    # tune: the tuned file is written whole or not at all
    from hyperftc.errors import ConfigError
    from hyperftc.fileio import atomic_write_text

    with pytest.raises(ConfigError, match="no space left"):
        atomic_write_text(full_disk / "t.toml", "x" * 200_000)
    assert not (full_disk / "t.toml").exists()


# ------------------------------------------------------------------ 6. run caps
def test_reproduce_cap_counts_every_stage(work, capsys, no_runs):
    from hyperftc.experiments.reproduce import planned_runs

    total = planned_runs(21)
    assert total > 1500
    err = _refused(["reproduce", "--out", "rep", "--max-runs", str(total - 1)], capsys)
    assert f"{total:,} runs" in err
    assert not (work / "rep").exists()


def test_reproduce_default_study_fits_its_default_cap():
    """``make run`` (``hyperftc reproduce`` with its defaults) is not refused by its own cap:
    the whole default study counts fewer runs than the default ``--max-runs``."""
    from hyperftc.cli.common import REPRODUCE_MAX_RUNS
    from hyperftc.cli.main import build_parser
    from hyperftc.experiments.reproduce import planned_runs

    args = build_parser().parse_args(["reproduce"])
    assert args.max_runs == REPRODUCE_MAX_RUNS
    from hyperftc.cli.common import grid_size

    total = planned_runs(grid_size(args.loss))
    assert total <= args.max_runs
