"""Sine and cosine of the two angles of the equations of motion, fast and to libm accuracy.

The dynamics need sin and cos of the angle of attack and of the flight-path angle at
every RK4 stage and every controller sample, and glibc's ``sincos`` was about a quarter
of a closed-loop run.  :func:`sincos2` evaluates, when both angles lie within
+/-pi/4 (every flight the model describes), the minimax polynomials of fdlibm's
``__kernel_sin`` / ``__kernel_cos`` (Sun Microsystems, 1993; the same coefficients are
in FreeBSD msun and musl), whose error on [-pi/4, pi/4] is below one unit in the last
place; otherwise it calls libm.  One test for both angles keeps the compiled stage code
one straight block in the common case (a branch per angle cost more than it saved).

The tests check the polynomials against ``math.sin``/``math.cos`` to one ulp over the
whole interval and the libm path beyond it.  Both paths are analytic, so the
complex-step linearisation sees exact derivatives.
"""

from __future__ import annotations

import numpy as np

from hyperftc.numerics import kernel

#: The polynomials are used when both angles are within +/- PIO4.
PIO4 = 0.7853981633974483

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
def sincos_kernel(x):
    """``(sin x, cos x)`` by fdlibm's kernel polynomials; valid for |x| <= pi/4 only."""
    z = x * x
    w = z * z
    r = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6)
    s = x + z * x * (S1 + z * r)
    rc = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6))
    hz = 0.5 * z
    c1 = 1.0 - hz
    c = c1 + (((1.0 - c1) - hz) + z * rc)
    return s, c


@kernel(inline=True)
def sincos2(a, b):
    """``(sin a, cos a, sin b, cos b)``: polynomials when |a|, |b| <= pi/4, else libm."""
    if abs(a) <= PIO4 and abs(b) <= PIO4:
        sa, ca = sincos_kernel(a)
        sb, cb = sincos_kernel(b)
        return sa, ca, sb, cb
    return np.sin(a), np.cos(a), np.sin(b), np.cos(b)
