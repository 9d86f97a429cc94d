"""Small-signal stability of the sampled closed loop (plant + controller + actuators).

The one-sample map z_k -> z_(k+1) of the compiled loop, with z the plant state,
the controller's internal state and the held actuator positions, is
differentiated by central differences about a trim point; its eigenvalues are
the closed-loop poles in the z-plane (|z| < 1: stable), reported also as
s = ln(z)/dt.  This is how the controller defaults were checked against the
elastic modes (docs/control.md).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from hyperftc.faults.actuators import actuator_table
from hyperftc.simulation import loop
from hyperftc.vehicle.model import Vehicle, require_flexible
from hyperftc.vehicle.parameters import N_STATES, STATE_NAMES


@dataclasses.dataclass(frozen=True)
class ClosedLoopPole:
    z: complex
    s: complex
    dominant: tuple[str, ...]  # the largest components of the eigenvector


def closed_loop_poles(controller="pid", velocity: float = 8000.0, altitude: float = 80000.0,
                      vehicle: Vehicle | None = None, dt: float = 0.01, n_sub: int = 1,
                      rel_step: float = 1e-6) -> list[ClosedLoopPole]:
    """Poles of the linearised sampled closed loop at a level-flight trim, largest |z| first."""
    from hyperftc.simulation.simulate import get_controller

    vehicle = Vehicle() if vehicle is None else vehicle
    require_flexible(vehicle, "the closed-loop poles")
    ctrl = get_controller(controller)
    tr = vehicle.trim(velocity, altitude)
    p = vehicle.packed
    cp, cs0 = ctrl.build(vehicle, tr.state, tr.control, dt)
    refs = np.zeros((2, 5))
    refs[:, 0] = velocity
    refs[:, 2] = altitude
    act = actuator_table(vehicle.params.phi_limits, (-10.0, 10.0), dt)  # no saturation
    bounds = loop.free_bounds(vehicle.params)
    faults = np.zeros((0, 5))
    noise = np.zeros((0, N_STATES))
    nx, ns = N_STATES, cs0.size

    def step(z):
        x = z[:nx].copy()
        cs = z[nx:nx + ns].copy()
        u = z[nx + ns:].copy()
        out = loop.new_output(2)
        loop.run_closed_loop(type(ctrl).step, x, u, p, p, cp, cs, refs, faults, act, noise=noise,
                             dt=dt, n_sub=n_sub, bounds=bounds, out=out)
        xs, us, _, _ = loop.split_output(out)
        return np.concatenate([xs[1], cs, us[0, [loop.C_PHI_POS, loop.C_DE_POS]]])

    z0 = np.concatenate([tr.state, cs0, tr.control])
    for _ in range(3):  # settle the controller's internal state onto its fixed point
        z0 = step(z0)
    n = z0.size
    J = np.empty((n, n))
    for j in range(n):
        h = rel_step * max(1.0, abs(z0[j]))
        zp = z0.copy()
        zm = z0.copy()
        zp[j] += h
        zm[j] -= h
        J[:, j] = (step(zp) - step(zm)) / (2 * h)
    w, V = np.linalg.eig(J)
    names = list(STATE_NAMES) + [f"controller[{i}]" for i in range(ns)] + ["phi_pos", "delta_e_pos"]
    order = np.argsort(-np.abs(w))
    out = []
    for i in order:
        zc = complex(w[i])
        s = complex(np.log(zc) / dt) if zc != 0 else complex(-np.inf)
        top = np.argsort(-np.abs(V[:, i]))[:3]
        out.append(ClosedLoopPole(zc, s, tuple(names[t] for t in top)))
    return out


def spectral_radius(poles: list[ClosedLoopPole], ignore_integrators: bool = True, tol: float = 1e-7) -> float:
    """Largest |z|, ignoring (optionally) the exact integrators at z = 1 that no loop feeds back."""
    mags = [abs(p.z) for p in poles if not (ignore_integrators and abs(p.z - 1.0) < tol)]
    return max(mags) if mags else 0.0
