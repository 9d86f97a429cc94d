"""The controller interface of the simulator (Python side).

A controller is a frozen dataclass of design parameters.  ``build`` turns it,
for one run, into the arrays the compiled loop samples: parameters ``cp`` and an
initial internal state ``cs`` (see :mod:`hyperftc.controllers.layout`).  The
nominal vehicle it is given is the controller's *model* of the plant, which in
uncertainty studies differs from the simulated vehicle.  Its ``step`` kernel, with the
common signature ``step(cp, cs, pn, t, x, ref, u_meas, u_out, log)``, is what the
compiled loop samples; :func:`~hyperftc.controllers.registry.register` makes the class
known by name (``docs/controllers.md``).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import typing

import numpy as np

from hyperftc.controllers.guidance import init_guidance, pack_guidance
from hyperftc.controllers.layout import GS, G, declare, names
from hyperftc.controllers.registry import register
from hyperftc.numerics import kernel


def _is_number(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


@functools.lru_cache(maxsize=None)
def _type_hints(cls) -> dict:
    """The resolved field types of a class (cached: resolving them costs milliseconds)."""
    return typing.get_type_hints(cls)


def check_fields(obj, where: str) -> None:
    """Check every field of the frozen dataclass ``obj`` against its declared type
    (``float``, ``int``, ``str``, a tuple of floats or a dataclass) and store numbers as
    plain floats/ints; a wrong type or a non-finite number raises a one-line ConfigError."""
    from hyperftc.errors import ConfigError

    hints = _type_hints(type(obj))  # type: ignore[arg-type]  # mypy finds type[Any] unhashable
    for f in dataclasses.fields(obj):
        t, v = hints.get(f.name), getattr(obj, f.name)
        origin = typing.get_origin(t)
        if t is float or t is int:
            ok = _is_number(v) and math.isfinite(v) and (t is float or float(v).is_integer())
            if not ok:
                raise ConfigError(f"{where} parameter {f.name} must be a finite "
                                  f"{'number' if t is float else 'integer'}, got {v!r}")
            object.__setattr__(obj, f.name, t(v))
        elif t is str:
            if not isinstance(v, str):
                raise ConfigError(f"{where} parameter {f.name} must be a string, got {v!r}")
        elif origin is tuple:
            n = len(typing.get_args(t))
            if not (isinstance(v, (tuple, list)) and len(v) == n
                    and all(_is_number(e) and math.isfinite(e) for e in v)):
                raise ConfigError(f"{where} parameter {f.name} must be a list of {n} finite "
                                  f"numbers, got {v!r}")
            object.__setattr__(obj, f.name, tuple(float(e) for e in v))
        elif isinstance(t, type) and dataclasses.is_dataclass(t) and not isinstance(v, t):
            raise ConfigError(f"{where} parameter {f.name} must be a table of "
                              f"{t.__name__} parameters, got {v!r}")


@dataclasses.dataclass(frozen=True)
class Guidance:
    """Altitude-guidance gains shared by PID and L1 (eqs. 25-33) and its command filters."""

    K_h: float = 0.5  # 1/s, altitude loop (eq. 26)
    K_gamma: float = 1.0  # 1/s, flight-path loop (eq. 29)
    K_theta: float = 3.0  # 1/s, pitch-attitude loop (eq. 32)
    w_theta: float = 12.0  # rad/s, command filter on theta_c
    w_q: float = 15.0  # rad/s, command filter on Q_c
    zeta_f: float = 0.9
    w_eta: float = 1.0  # rad/s, filter on measured eta for the model terms (0 = frozen at trim)
    gamma_max_deg: float = 10.0  # flight-path command limit
    alpha_max_deg: float = 10.0  # angle-of-attack command limit

    def __post_init__(self):
        from hyperftc.errors import ConfigError

        check_fields(self, "guidance")
        for f in dataclasses.fields(self):
            if getattr(self, f.name) < 0:
                raise ConfigError(f"guidance parameter {f.name} must be >= 0, "
                                  f"got {getattr(self, f.name)!r}")


class Controller:
    """Base class; subclasses set ``name``, ``step``, ``n_params``, ``n_state`` and implement
    ``_pack`` (see ``docs/controllers.md``).

    ``tunables`` declares the parameters a tuner may search: a mapping from a parameter
    path (``"pitch_gains.0"``, ``"pitch.K"``: dataclass fields, tuple indices) to
    ``(low, high)`` bounds.
    """

    name: str
    n_params: int
    n_state: int
    step: typing.ClassVar[typing.Callable[..., None]]  # a kernel, set as staticmethod(fn)
    tunables: dict = {}
    #: what the vehicle must have for this controller to fly it (vehicle attributes such
    #: as ``"elastic"``); a run on a vehicle without says so in one line
    requires: tuple[str, ...] = ()

    @classmethod
    def from_config(cls, scenario: str = "cruise", **params):
        """An instance from configuration parameters (a name's defaults may depend on the
        scenario, e.g. the paper's PID gains); see :meth:`coerce`."""
        return cls(**cls.coerce(params))

    @classmethod
    def coerce(cls, params) -> dict:
        """Plain configuration values (from JSON or TOML) as the fields expect them: a
        mapping for a field whose default is a dataclass updates that default, a list for a
        tuple field becomes a tuple.  Unknown names are refused."""
        from hyperftc.errors import ConfigError

        fields: dict[str, dataclasses.Field] = ({f.name: f for f in dataclasses.fields(cls)}
                                                if dataclasses.is_dataclass(cls) else {})
        out = {}
        for k, v in dict(params).items():
            f = fields.get(k)
            if f is None:
                known = ", ".join(fields) or "none"
                raise ConfigError(f"controller {cls.name!r} has no parameter {k!r} (parameters: {known})")
            default = f.default if f.default is not dataclasses.MISSING else None
            if isinstance(v, dict) and dataclasses.is_dataclass(default):
                try:
                    v = dataclasses.replace(default, **v)  # type: ignore[type-var]  # an instance
                except TypeError as exc:
                    raise ConfigError(f"controller {cls.name!r}, {k}: {exc}") from None
            elif isinstance(v, list) and isinstance(default, tuple):
                v = tuple(v)
            out[k] = v
        return out

    def build(self, nominal, x0: np.ndarray, u0: np.ndarray, dt: float, faults=()):
        cp = np.zeros(self.n_params)
        cs = np.zeros(self.n_state)
        g = getattr(self, "guidance", Guidance())
        if nominal.params.guidance:  # the vehicle's own gains ([guidance]), then the controller's
            default = Guidance()  # changes of the default (a design's own choices) on top
            own = {f.name: getattr(g, f.name) for f in dataclasses.fields(g)
                   if getattr(g, f.name) != getattr(default, f.name)}
            try:
                g = dataclasses.replace(default, **{**dict(nominal.params.guidance), **own})
            except TypeError:
                from hyperftc.errors import ConfigError

                raise ConfigError(f"vehicle [guidance]: unknown gain in "
                                  f"{', '.join(n for n, _ in nominal.params.guidance)}") from None
        pack_guidance(cp, dt=dt, K_h=g.K_h, K_gamma=g.K_gamma, K_theta=g.K_theta,
                      gamma_max=math.radians(g.gamma_max_deg),
                      alpha_max=math.radians(g.alpha_max_deg),
                      phi_limits=nominal.params.phi_limits,
                      de_limits=nominal.params.delta_e_limits,
                      w_theta=g.w_theta, w_q=g.w_q, zeta_f=g.zeta_f, w_eta=g.w_eta,
                      elastic=getattr(nominal, "elastic", True))
        init_guidance(cs, x0)
        self._pack(cp, cs, nominal, x0, u0, dt, faults)
        return cp, cs

    def _pack(self, cp, cs, nominal, x0, u0, dt, faults):  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def configuration_name(self) -> str:
        """The configuration flown: a named configuration (``l1``, ``pid-tuned``), a TOML
        file's path, or the class's ``name``."""
        return getattr(self, "_configuration", None) or self.name

    def config(self) -> dict:
        """``{"name": configuration_name, "class": name (when it differs), parameters}``."""
        flown = self.configuration_name
        head = {"name": flown} if flown == self.name else {"name": flown, "class": self.name}
        return {**head, **dataclasses.asdict(self)}  # type: ignore[call-overload]  # subclasses are dataclasses

    #: the signals this controller logs, declared (:func:`~hyperftc.controllers.layout.log_layout`):
    #: the columns of its log row, by name; ``log_names`` is derived from it
    log_layout: typing.ClassVar[typing.Any] = declare("NoLog", ())
    #: the unit of each logged signal (every one has a unit; checked at registration)
    log_units: typing.ClassVar[typing.Mapping[str, str]] = {}
    log_names: typing.ClassVar[tuple[str, ...]] = ()

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        cls.log_names = names(cls.log_layout)


# open-loop parameters after the guidance header: the held controls
OL_PHI, OL_DE = G.END, G.END + 1


@kernel(inline=True)
def open_loop_step(cp, cs, pn, t, x, ref, u_meas, u_out, log):
    """Hold the trim controls."""
    u_out[0] = cp[OL_PHI]
    u_out[1] = cp[OL_DE]


@register(aliases=("openloop", "none"))
@dataclasses.dataclass(frozen=True)
class OpenLoop(Controller):
    """Holds the trim controls (for open-loop tests of the plant)."""

    name = "open-loop"
    step = staticmethod(open_loop_step)
    n_params = G.END + 2
    n_state = GS.END

    def _pack(self, cp, cs, nominal, x0, u0, dt, faults):
        cp[OL_PHI] = u0[0]
        cp[OL_DE] = u0[1]
