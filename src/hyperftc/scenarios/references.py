"""Reference trajectories with their derivatives (paper Sec. 4, eqs. 55 and 56).

A :class:`Scenario` evaluates, on an array of times, the velocity reference and
its rate, and the altitude reference with its first and second derivatives
(the altitude loop's feed-forward).  Columns follow :data:`REF_NAMES`.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from pathlib import Path
from typing import Callable

import numpy as np

from hyperftc.errors import ConfigError


#: Columns of a reference table: V_r, dV_r/dt, h_r, dh_r/dt, d2h_r/dt2.
class R(enum.IntEnum):
    """Columns of a reference table (one row per controller sample)."""

    V = 0  # V_ref, ft/s
    V_dot = 1  # ft/s^2
    h = 2  # h_ref, ft
    h_dot = 3  # ft/s
    h_ddot = 4  # ft/s^2


REF_NAMES = ("V_ref", "V_ref_dot", "h_ref", "h_ref_dot", "h_ref_ddot")  # column names, in R order
assert len(REF_NAMES) == len(R)


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A named reference ``fn(t) -> (len(t), 5)`` array and its initial flight condition."""

    name: str
    fn: Callable[[np.ndarray], np.ndarray]
    description: str = ""
    default_duration: float = 500.0
    _tables: dict = dataclasses.field(default_factory=dict, init=False, repr=False,
                                      compare=False)

    def __call__(self, t) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return self.fn(t)

    def table(self, n: int, dt: float) -> np.ndarray:
        """The reference at t = k dt, k = 0..n, read-only.

        The last few grids are kept, so the runs of a sweep or a campaign evaluate their
        shared reference once (for the manoeuvre that is ~1.5 ms of a ~20 ms run).
        """
        key = (int(n), float(dt))
        tab = self._tables.get(key)
        if tab is None:
            tab = np.ascontiguousarray(self(np.arange(key[0] + 1) * key[1]), dtype=float)
            tab.setflags(write=False)
            grids = [k for k in self._tables if k != "initial"]
            if len(grids) >= 4:
                self._tables.pop(grids[0])
            self._tables[key] = tab
        return tab

    def initial(self) -> tuple[float, float, float]:
        """(V, h, gamma) at t = 0: the trim point a run starts from."""
        got = self._tables.get("initial")
        if got is None:
            r = self(np.array([0.0]))[0]
            gamma = math.asin(max(-1.0, min(1.0, r[3] / r[0])))
            got = self._tables["initial"] = (float(r[0]), float(r[2]), gamma)
        return got


def cruise(velocity: float = 8000.0, altitude: float = 80000.0) -> Scenario:
    """The paper's horizontal flight, Sec. 4.1: constant V and h."""

    def fn(t):
        out = np.zeros((t.size, 5))
        out[:, 0] = velocity
        out[:, 2] = altitude
        return out

    return Scenario("cruise", fn, f"level flight at {velocity:g} ft/s, {altitude:g} ft")


def velocity_profile(t, V0=8000.0, V_final=10000.0, t0=100.0, t1=400.0, blend=10.0):
    """Eq. (55): constant, parabolic blend, ramp, parabolic blend, constant.

    With the paper's numbers (V0 = 8000, V_final = 10000, t in 100..400 s, 10 s blends)
    the ramp slope is 200/29 ft/s^2 and the profile is C^1.
    """
    dV = V_final - V0
    span = t1 - t0
    slope = dV / (span - blend)  # 2000/290 = 200/29
    a = slope / (2 * blend)  # 10/29
    V = np.full_like(t, V0)
    Vd = np.zeros_like(t)
    m1 = (t >= t0) & (t < t0 + blend)
    V[m1] = V0 + a * (t[m1] - t0) ** 2
    Vd[m1] = 2 * a * (t[m1] - t0)
    m2 = (t >= t0 + blend) & (t < t1 - blend)
    V[m2] = V0 + slope * (t[m2] - (t0 + blend / 2))
    Vd[m2] = slope
    m3 = (t >= t1 - blend) & (t < t1)
    V[m3] = V0 + dV - a * (t[m3] - t1) ** 2
    Vd[m3] = -2 * a * (t[m3] - t1)
    V[t >= t1] = V_final
    return V, Vd


def altitude_profile(t, h0=80000.0, h_final=100000.0, t0=100.0, t1=400.0):
    """Our reading of the garbled eq. (56): the cycloidal climb.

    h_r = h0 + dh [tau - sin(2 pi tau) / (2 pi)], tau = (t - t0)/(t1 - t0): meets both
    end points with zero climb rate and zero acceleration (docs/simulation.md).
    """
    T = t1 - t0
    dh = h_final - h0
    t = np.asarray(t, dtype=float)
    h = np.where(t < t1, h0, h_final)  # before the climb and after it
    hd = np.zeros_like(h)
    hdd = np.zeros_like(h)
    inside = (t > t0) & (t < t1)
    tau = (t[inside] - t0) / T
    s = np.sin(2 * np.pi * tau)  # sin and cos once each, on the climb only
    h[inside] = h0 + dh * (tau - s / (2 * np.pi))
    hd[inside] = dh / T * (1 - np.cos(2 * np.pi * tau))
    hdd[inside] = dh / T**2 * 2 * np.pi * s
    return h, hd, hdd


def maneuver(V0: float = 8000.0, V_final: float = 10000.0, h0: float = 80000.0,
             h_final: float = 100000.0, t0: float = 100.0, t1: float = 400.0) -> Scenario:
    """The paper's pitching manoeuvre, Sec. 4.2: eq. (55) and the cycloidal eq. (56)."""

    def fn(t):
        out = np.empty((t.size, 5))
        out[:, 0], out[:, 1] = velocity_profile(t, V0, V_final, t0, t1)
        out[:, 2], out[:, 3], out[:, 4] = altitude_profile(t, h0, h_final, t0, t1)
        return out

    return Scenario("maneuver", fn, f"climb {h0:g} -> {h_final:g} ft and accelerate "
                    f"{V0:g} -> {V_final:g} ft/s between {t0:g} s and {t1:g} s")


def piecewise(times, velocities, altitudes, name: str = "piecewise") -> Scenario:
    """A user reference through way-points, joined by smooth (cycloidal) segments.

    Between consecutive way-points V and h each move with the cycloidal shape
    (zero rate at every way-point), so rates and accelerations are continuous.
    """
    t_k = np.asarray(times, float)
    V_k = np.asarray(velocities, float)
    h_k = np.asarray(altitudes, float)
    if not (t_k.ndim == 1 and t_k.size >= 2 and t_k.shape == V_k.shape == h_k.shape):
        raise ConfigError("piecewise reference needs equal-length lists of at least 2 points")
    if not np.all(np.diff(t_k) > 0):
        raise ConfigError("piecewise reference times must increase strictly")
    if not (np.all(np.isfinite(V_k)) and np.all(V_k > 0) and np.all(np.isfinite(h_k))):
        raise ConfigError("piecewise reference velocities must be positive and altitudes finite")

    def fn(t):
        out = np.zeros((t.size, 5))
        out[:, 0] = V_k[0]
        out[:, 2] = h_k[0]
        for i in range(t_k.size - 1):
            a, b = t_k[i], t_k[i + 1]
            if i == 0:
                sel = t < b
            else:
                sel = (t >= a) & (t < b)
            h, hd, hdd = altitude_profile(t[sel], h_k[i], h_k[i + 1], a, b)
            V, Vd, _ = altitude_profile(t[sel], V_k[i], V_k[i + 1], a, b)
            out[sel, 0], out[sel, 1] = V, Vd
            out[sel, 2], out[sel, 3], out[sel, 4] = h, hd, hdd
        last = t >= t_k[-1]
        out[last, 0] = V_k[-1]
        out[last, 2] = h_k[-1]
        return out

    return Scenario(name, fn, f"way-points at t = {', '.join(f'{v:g}' for v in t_k)} s",
                    default_duration=float(t_k[-1]))


def from_table(path: str | Path, name: str | None = None) -> Scenario:
    """A reference from a CSV file with columns ``t, V, h`` (header line allowed).

    The table is interpolated with a C^2 cubic spline (clamped: zero end slopes), whose
    derivatives give the rates.
    """
    import io
    import warnings

    from scipy.interpolate import CubicSpline

    from hyperftc.fileio import read_text

    path = Path(path)
    try:
        missing = not path.exists()
    except OSError:
        missing = False  # reported by the reader
    if missing:
        raise ConfigError(f"reference table not found: {path}")
    text = read_text(path, "reference table")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # an empty table is reported below, in one line
            data = np.genfromtxt(io.StringIO(text), delimiter=",", names=True)
        t = np.atleast_1d(np.asarray(data["t"], float))
        V = np.atleast_1d(np.asarray(data["V"], float))
        h = np.atleast_1d(np.asarray(data["h"], float))
    except (ValueError, KeyError, IndexError, TypeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: expected CSV columns t, V, h ({exc})".splitlines()[0]) from None
    except OSError as exc:
        raise ConfigError(f"cannot read reference table {path}: {exc.strerror or exc}") from None
    if t.size < 2 or not np.all(np.diff(t) > 0) or not np.all(np.isfinite(np.r_[t, V, h])):
        raise ConfigError(f"{path}: need >= 2 rows, strictly increasing t and finite V, h")
    if not np.all(V > 0):
        raise ConfigError(f"{path}: velocities V must be positive (ft/s)")
    sV = CubicSpline(t, V, bc_type="clamped")
    sh = CubicSpline(t, h, bc_type="clamped")

    def fn(tt):
        tc = np.clip(tt, t[0], t[-1])
        inside = (tt >= t[0]) & (tt <= t[-1])
        out = np.empty((tt.size, 5))
        out[:, 0] = sV(tc)
        out[:, 1] = np.where(inside, sV(tc, 1), 0.0)
        out[:, 2] = sh(tc)
        out[:, 3] = np.where(inside, sh(tc, 1), 0.0)
        out[:, 4] = np.where(inside, sh(tc, 2), 0.0)
        return out

    return Scenario(name or path.stem, fn, f"table {path.name}", default_duration=float(t[-1]))


SCENARIOS: dict[str, Callable[[], Scenario]] = {"cruise": cruise, "maneuver": maneuver}
_BUILT_IN: dict[str, Scenario] = {}
_CRUISE: dict[tuple[float, float], Scenario] = {}
_MANEUVER: dict[tuple, Scenario] = {}


def get_scenario(spec: "str | Scenario", vehicle=None) -> Scenario:
    """A scenario by name (``cruise``, ``maneuver``/``manoeuvre``) or a CSV table path.

    With a ``vehicle`` (a :class:`~hyperftc.vehicle.Vehicle`), ``cruise`` is level flight
    at that vehicle's reference condition (its data file's ``[reference]`` table; the
    paper's 8000 ft/s, 80,000 ft when the file has none); a vehicle with a
    ``maneuver_profile`` (the winged cone) flies ``maneuver`` as the paper's climb and
    acceleration between that profile's end points.
    """
    if isinstance(spec, Scenario):
        return spec
    key = str(spec).strip().lower()
    if key == "manoeuvre":
        key = "maneuver"
    if key == "maneuver" and getattr(vehicle, "maneuver_profile", None) is not None:
        prof = vehicle.maneuver_profile  # (V0, V_final, h0, h_final): the vehicle's own
        if prof not in _MANEUVER:
            _MANEUVER[prof] = maneuver(*prof)
        return _MANEUVER[prof]
    if key == "cruise" and vehicle is not None:
        cond = (vehicle.params.cruise_velocity, vehicle.params.cruise_altitude)
        if cond != (8000.0, 80000.0):
            if cond not in _CRUISE:
                _CRUISE[cond] = cruise(*cond)
            return _CRUISE[cond]
    if key in SCENARIOS:
        if key not in _BUILT_IN:  # one instance per name, so its reference tables are reused
            _BUILT_IN[key] = SCENARIOS[key]()
        return _BUILT_IN[key]
    if key.endswith(".csv"):
        return from_table(spec)
    raise ConfigError(f"unknown scenario {spec!r}; choose from {', '.join(SCENARIOS)} "
                      "or give a CSV table (t, V, h)")
