"""The exploratory batched loop (benchmarks/batched_loop.py) flies each run exactly as the
scalar loop does: same status, same number of rows, same output block bit for bit.  (Not the
``columns`` variant: see docs/simulation.md, "Batched loop: measured".)  The suite checks the
PID kernel (compiling each batched variant costs 30-40 s on a cold cache); ``make bench``
(``benchmarks/bench_batched.py``) checks both controllers' runs (status, rows, last row, bit
for bit) as it times them."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "batched_loop.py"


@pytest.fixture(scope="module")
def batched():
    spec = importlib.util.spec_from_file_location("batched_loop", _PATH)
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("batched_loop", mod)  # numba's cache reloads compiled code by module name
    spec.loader.exec_module(mod)
    return mod


# runs ending at different times: one flies to the end, the others diverge after their fault
FAULTS = [("loss:elevator:0.1@2",), ("loss:elevator:0.95@1",), ("loss:elevator:0.5@5",),
          ("loss:elevator:0.99@0.5",)]


@pytest.mark.parametrize("controller", ["pid"])
@pytest.mark.parametrize("variant,layout", [("lockstep", "aos")])
def test_batched_runs_equal_scalar_runs(batched, controller, variant, layout):
    cases = batched.Cases(controller, FAULTS, duration=20.0)
    ref = cases.scalar()
    assert len({rows for _, rows, _ in ref}) > 1, "the cases must end at different times"
    status, rows, out, _ = cases.batched(variant, layout)
    for r, (s, n, o) in enumerate(ref):
        assert (status[r], rows[r]) == (s, n), f"run {r}"
        assert np.array_equal(out[r, :n], o[:n], equal_nan=True), f"run {r}"


def test_final_state_without_history(batched):
    """With a one-row scratch output the state array ends at each run's last logged state."""
    cases = batched.Cases("pid", FAULTS, duration=20.0)
    ref = cases.scalar()
    status, rows, out, X = cases.batched("lockstep", "soa", history=False)
    for r, (s, n, o) in enumerate(ref):
        assert (status[r], rows[r]) == (s, n)
        assert np.array_equal(out[r, 0], o[n - 1], equal_nan=True)
        if s == 0:
            assert np.array_equal(X[r], o[n - 1, :11])
