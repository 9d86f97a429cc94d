"""The closed loop and simulate() of this tree against another tree's (a commit before a change).

Run:  .venv/bin/python benchmarks/bench_loop_ab.py OTHER_SRC [--repeat N]

e.g. ``git worktree add --detach /tmp/before fed09a7`` and ``OTHER_SRC=/tmp/before/src``.
Each tree is timed in processes of its own (one ``PYTHONPATH`` each), alternately, ``--rounds``
times (two by default):
a 500 s manoeuvre with an elevator loss of 0.2 at 150 s per controller, after a warm-up run
that compiles or loads its loop; best of ``--repeat`` in CPU time (``time.process_time``:
the machine may be shared). Prints both trees' times and the ratio this / other.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

CONTROLLERS = ("pid", "l1", "mrac", "indi")

_CHILD = """
import json, sys, time
from hyperftc.simulation.simulate import run_arrays, simulate
out = {}
for c in %r:
    run_arrays("maneuver", c, duration=5.0)
    loop = sim = 1e9
    for _ in range(int(sys.argv[1])):
        t0 = time.process_time(); run_arrays("maneuver", c, ["loss:elevator:0.2@150"], duration=500.0)
        loop = min(loop, time.process_time() - t0)
        t0 = time.process_time(); simulate("maneuver", c, ["loss:elevator:0.2@150"], duration=500.0)
        sim = min(sim, time.process_time() - t0)
    out[c] = [loop, sim]
print(json.dumps(out))
""" % (CONTROLLERS,)


def timed(src: str, repeat: int) -> dict:
    env = {**os.environ, "PYTHONPATH": src, "OPENBLAS_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", _CHILD, str(repeat)], env=env, check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("other", help="the other tree's src folder")
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--rounds", type=int, default=2,
                    help="processes per tree, alternating (the best of them counts: one process's "
                         "memory layout can cost 10 %%)")
    a = ap.parse_args()
    mine = str(Path(__file__).resolve().parents[1] / "src")
    best: dict = {"this": {}, "other": {}}
    for _ in range(a.rounds):
        for label, src in (("other", a.other), ("this", mine)):
            for c, v in timed(src, a.repeat).items():
                old = best[label].get(c, [1e9, 1e9])
                best[label][c] = [min(old[0], v[0]), min(old[1], v[1])]
    print(f"{'controller':<12}{'loop ms (other / this)':>26}{'ratio':>8}"
          f"{'simulate ms (other / this)':>30}{'ratio':>8}")
    for c in CONTROLLERS:
        (lo, so), (lt, st) = best["other"][c], best["this"][c]
        print(f"{c:<12}{f'{1e3 * lo:.1f} / {1e3 * lt:.1f}':>26}{lt / lo:>8.3f}"
              f"{f'{1e3 * so:.1f} / {1e3 * st:.1f}':>30}{st / so:>8.3f}")


if __name__ == "__main__":
    main()
