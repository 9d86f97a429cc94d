"""Sine and cosine of the flight angles, by polynomial, to libm accuracy.

The equations of motion need sin and cos of the angle of attack and of the flight-path
angle at every RK4 stage and every controller sample; glibc's ``sincos`` was about a
quarter of a closed-loop run.  The model's angles are small (its aerodynamic fits are
polynomials in alpha about a fraction of a degree, and the simulator stops a run whose
angles leave :data:`ANGLE_LIMIT`), so :func:`sincos` evaluates the minimax polynomials
of fdlibm's ``__kernel_sin`` / ``__kernel_cos`` (Sun Microsystems, 1993; the same
coefficients are in FreeBSD msun and musl) with no argument reduction and no branch.

Accuracy against ``math.sin``/``math.cos`` (checked by the tests): within one unit in
the last place for |x| <= pi/4 = :data:`ANGLE_LIMIT`, the model's angle domain;
outside it the error grows smoothly (about 3e-15 at 0.9 rad, 4e-14 at 1 rad, 1e-10 at
1.5 rad), so the RK4 stages of a run that is just leaving the domain stay accurate
until the simulator stops it.  Being polynomial the functions are analytic, so the
complex-step linearisation sees exact derivatives.
"""

from __future__ import annotations

from hyperftc.numerics import kernel

#: The model's angle domain: |alpha|, |gamma| <= pi/4 (45 deg).
ANGLE_LIMIT = 0.7853981633974483

# fdlibm k_sin.c: sin(x) ~ x + S1 x^3 + ... + S6 x^13 on [-pi/4, pi/4]
S1 = -1.66666666666666324348e-01
S2 = 8.33333333332248946124e-03
S3 = -1.98412698298579493134e-04
S4 = 2.75573137070700676789e-06
S5 = -2.50507602534068634195e-08
S6 = 1.58969099521155010221e-10
# fdlibm k_cos.c: cos(x) ~ 1 - x^2/2 + C1 x^4 + ... + C6 x^14 on [-pi/4, pi/4]
C1 = 4.16666666666666019037e-02
C2 = -1.38888888888741095749e-03
C3 = 2.48015872894767294178e-05
C4 = -2.75573143513906633035e-07
C5 = 2.08757232129817482790e-09
C6 = -1.13596475577881948265e-11


@kernel(inline=True)
def sincos(x):
    """``(sin x, cos x)`` for |x| <= :data:`ANGLE_LIMIT` (see the module docstring)."""
    z = x * x
    w = z * z
    r = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6)
    s = x + z * x * (S1 + z * r)
    rc = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6))
    hz = 0.5 * z
    c1 = 1.0 - hz
    c = c1 + (((1.0 - c1) - hz) + z * rc)  # 1 - z/2 + z rc, with the rounding of 1 - z/2 kept
    return s, c

