"""Array layouts shared by the controller kernels, and how a controller declares its own.

A controller is a value with parameters ``cp`` (float array) and an internal state
``cs`` (float array), sampled by the simulator every ``dt``, that writes the signals it
logs into a row ``log``.  Both arrays start with the altitude-guidance header (:class:`G`
and :class:`GS`) every guided controller shares, and the log with the guidance's signals
(:data:`GL`); each controller *declares* what follows (:func:`declare`): the entries by
name, in order, with a size where an entry is a block; offsets and the total size
(``END``) are derived, never numbered by hand.  Each controller logs its own signals
(:data:`GL` and its own declared layout, with units), and registration checks the
declarations (:func:`~hyperftc.controllers.registry.check_controller_class`).
"""

import enum
from typing import Any, Iterable, Sequence


def declare(name: str, entries: Iterable, after: Any = None) -> Any:
    """A layout: an :class:`~enum.IntEnum` of the offsets of ``entries`` (names, or
    ``(name, size)`` pairs for blocks), placed one after another from ``after`` (a
    layout's ``END``, an offset, or 0), and ``END``, the offset after the last."""
    start = 0 if after is None else int(getattr(after, "END", after))
    members, at = [], start
    for e in entries:
        n, size = (e, 1) if isinstance(e, str) else (e[0], int(e[1]))
        if size < 1 or n == "END":
            raise ValueError(f"layout {name}: bad entry {e!r}")
        members.append((n, at))
        at += size
    members.append(("END", at))
    return enum.IntEnum(name, members)  # typed Any: its members are known at run time only


def entries(layout: "type[enum.IntEnum]") -> tuple[int, ...]:
    """The offsets of a layout's entries in order (not ``END``): ``A, B = entries(L)``
    gives a module its constants, and fails at import if the two lists disagree."""
    return tuple(int(m) for m in layout if m.name != "END")


def names(layout: "type[enum.IntEnum]") -> tuple[str, ...]:
    """The entry names of a layout, in order (not ``END``)."""
    return tuple(m.name for m in layout if m.name != "END")


def log_layout(name: str, signals: Sequence[str], header: Any = None) -> Any:
    """A controller's log: ``header`` (:data:`GL` for a guided controller) then ``signals``."""
    return declare(name, [*(() if header is None else names(header)), *signals])


class G(enum.IntEnum):
    """Parameter header: sample time, guidance gains, limits, command-filter matrices."""

    dt = 0
    K_h = 1
    K_gamma = 2
    K_theta = 3
    gamma_max = 4  # sin of the flight-path command limit
    alpha_max = 5
    phi_min = 6
    phi_max = 7
    de_min = 8
    de_max = 9
    th_f11 = 10
    th_f12 = 11
    th_f21 = 12
    th_f22 = 13
    th_g1 = 14
    th_g2 = 15
    q_f11 = 16
    q_f12 = 17
    q_f21 = 18
    q_f22 = 19
    q_g1 = 20
    q_g2 = 21
    eta_a = 22  # pole of the first-order filter on measured eta (exp(-w dt)); 1 = frozen
    elastic = 23  # 1 when the model's vehicle has the elastic states (the flexible layout)
    END = 24


class GS(enum.IntEnum):
    """State header: command-filter states for theta_c and Q_c."""

    th_y = 0
    th_yd = 1
    q_y = 2
    q_yd = 3
    eta1 = 4  # filtered elastic deflections used by the control-oriented model
    eta2 = 5
    eta3 = 6
    xm = 7  # 11 entries (room for the longest flight layout): the state as the model sees it
    END = 18


#: Columns of the log row the closed loop gives every controller (its capacity; a
#: controller's declared log must fit, and the columns it does not declare stay 0).
N_LOG = 10

#: The guided controllers' log header: the guidance's commands (written by
#: :func:`~hyperftc.controllers.guidance.altitude_guidance`) and the two loops' demands.
GL = declare("GL", ("gamma_cmd", "theta_cmd", "Q_cmd", "a_V", "a_Q"))
#: Units of the header's signals.
GL_UNITS = {"gamma_cmd": "rad", "theta_cmd": "rad", "Q_cmd": "rad/s", "a_V": "ft/s^2",
            "a_Q": "rad/s^2"}
