"""The control-oriented terms every controller uses, for every vehicle form.

A controller's kernel calls :func:`control_terms` (and :func:`thrust_pitch`) with its
model's packed parameters; the packed array's last entry names the vehicle's form (its
``FORM_CODE``), and the call goes to that vehicle's own kernel: the flexible vehicle's
eq. (7) terms (:func:`hyperftc.vehicle.dynamics.control_terms`) or the winged cone's
(:func:`hyperftc.vehicle.winged_cone.flight_control_terms`).  Both take the state in the
vehicle's flight layout, whose header (V, h, gamma, theta, Q) every controller reads, and
return ``(V0, Vc, Q0, Qc, G0, Ga, de_eq, h_dot)``.  A branch on one packed number is all a
new vehicle costs the controllers (docs/winged_cone.md, "Flying it").
"""

from __future__ import annotations

from hyperftc.numerics import kernel
from hyperftc.vehicle import dynamics
from hyperftc.vehicle import winged_cone as wc
from hyperftc.vehicle.parameters import FORM_CODE as FLEXIBLE
from hyperftc.vehicle.parameters import X
from hyperftc.vehicle.winged_cone_parameters import FORM_CODE as WINGED_CONE

__all__ = ["FLEXIBLE", "WINGED_CONE", "control_terms", "thrust_pitch", "form_of"]


@kernel(inline=True)
def form_of(p):
    """The vehicle form of the packed parameters ``p`` (their last entry)."""
    return p[p.shape[0] - 1]


@kernel(inline=True)
def control_terms(x, phi, de_min, de_max, p):
    """``(V0, Vc, Q0, Qc, G0, Ga, de_eq, h_dot)`` of the vehicle whose packed parameters are
    ``p``, at the flight state ``x`` with its first input at ``phi`` (eq. 7 for the
    flexible vehicle)."""
    if form_of(p) == WINGED_CONE:
        return wc.flight_control_terms(x, phi, de_min, de_max, p)
    return dynamics.control_terms(x, phi, de_min, de_max, p)


@kernel(inline=True)
def thrust_pitch(x, p):
    """dQ_dot/dphi at the flight state ``x``: the pitch acceleration per unit of the first
    input (the flexible vehicle's thrust moment z_T T, eq. 2; zero for a vehicle with no
    thrust moment)."""
    if form_of(p) == WINGED_CONE:
        return 0.0
    rho = dynamics.density(x[X.h], p)
    return dynamics.pitch_terms(x, 1.0, p, rho)[0] - dynamics.pitch_terms(x, 0.0, p, rho)[0]
