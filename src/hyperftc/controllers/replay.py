"""A command history, replayed sample by sample (docs/ceiling.md §4).

The dynamic ceiling's witness: the commands an optimiser found are flown through the
compiled loop.  ``Replay`` issues command k at sample k; with ``gains`` it adds a
state feedback on the deviation from the planned states, u_k = u*_k + K (x*_k - x_k),
which keeps the loop on the plan against the round-off by which the optimiser's
arithmetic and the loop's differ (the open-loop vehicle is unstable, so without it the
round-off grows as exp(6.2 t) and leaves the plan within seconds).  The commands that
run issued are logged; flown again with no gains they give the same run to the bit.

Not registered by name: it needs its command table, which no name carries.
"""

from __future__ import annotations

import dataclasses
import enum

import numpy as np

from hyperftc.controllers.base import Controller
from hyperftc.controllers.layout import GS, G
from hyperftc.errors import ConfigError
from hyperftc.numerics import kernel
from hyperftc.vehicle.parameters import N_STATES


class RP(enum.IntEnum):
    """Parameters after the guidance header; the tables follow from ``END``: the commands
    (n x 2, sample-major), then with feedback the planned states (n x 11) and the gain
    (2 x 11, row-major)."""

    n = G.END
    feedback = G.END + 1
    END = G.END + 2


@kernel(inline=True)
def replay_step(cp, cs, pn, t, x, ref, u_meas, u_out, log):
    """Command k at t = k dt (the last one after the table), plus K (x*_k - x_k)."""
    n = int(cp[RP.n])
    k = int(t / cp[G.dt] + 0.5)
    if k > n - 1:
        k = n - 1
    u0 = cp[RP.END + 2 * k]
    u1 = cp[RP.END + 2 * k + 1]
    if cp[RP.feedback] != 0.0:
        plan = RP.END + 2 * n + N_STATES * k
        gain = RP.END + (2 + N_STATES) * n
        for j in range(N_STATES):
            d = cp[plan + j] - x[j]
            u0 += cp[gain + j] * d
            u1 += cp[gain + N_STATES + j] * d
    u_out[0] = u0
    u_out[1] = u1


@dataclasses.dataclass(frozen=True, eq=False)
class Replay(Controller):
    """Fly ``commands`` ((n, 2): phi, delta_e in rad, one per sample); with ``plan``
    ((n, 11) states) and ``gain`` ((2, 11)) add the feedback on the deviation."""

    commands: np.ndarray
    plan: np.ndarray | None = None
    gain: np.ndarray | None = None

    name = "replay"
    step = staticmethod(replay_step)
    n_state = GS.END

    def __post_init__(self):
        c = np.asarray(self.commands, float)
        if c.ndim != 2 or c.shape[1] != 2 or c.shape[0] < 1 or not np.all(np.isfinite(c)):
            raise ConfigError("replay commands must be a finite (n, 2) array")
        object.__setattr__(self, "commands", c)
        if (self.plan is None) != (self.gain is None):
            raise ConfigError("replay feedback needs both a plan and a gain")
        if self.plan is not None:
            p = np.asarray(self.plan, float)
            g = np.asarray(self.gain, float)
            if p.shape != (c.shape[0], N_STATES) or g.shape != (2, N_STATES):
                raise ConfigError(f"replay plan must be ({c.shape[0]}, {N_STATES}) and gain (2, {N_STATES})")
            object.__setattr__(self, "plan", p)
            object.__setattr__(self, "gain", g)

    @property
    def requires(self) -> tuple[str, ...]:  # type: ignore[override]  # per instance here
        """The feedback's plan and gain are in the flexible vehicle's eleven states."""
        return ("elastic",) if self.plan is not None else ()

    @property
    def n_params(self) -> int:  # type: ignore[override]
        n = self.commands.shape[0]
        return RP.END + 2 * n + (0 if self.plan is None else N_STATES * n + 2 * N_STATES)

    def _pack(self, cp, cs, nominal, x0, u0, dt, faults):
        n = self.commands.shape[0]
        cp[RP.n] = n
        cp[RP.feedback] = 0.0 if self.plan is None else 1.0
        cp[RP.END:RP.END + 2 * n] = self.commands.ravel()
        if self.plan is not None:
            cp[RP.END + 2 * n:RP.END + (2 + N_STATES) * n] = self.plan.ravel()
            cp[RP.END + (2 + N_STATES) * n:] = self.gain.ravel()  # type: ignore[union-attr]  # set with plan

    def config(self) -> dict:
        return {"name": self.name, "samples": int(self.commands.shape[0]),
                "feedback": self.plan is not None}
