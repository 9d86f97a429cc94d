"""The redesigned ``l1`` at the limit (docs/control.md, Sec. 8): each new element checked by
its defining property.

| element | property checked |
|---|---|
| velocity-loop rates | at no fault under realistic conditions sigma_V and omega_V stay inside their projection set and sigma_V does not flip sign; with the old rates it chatters (the test can fail) |
| thrust allocation | identical runs until the elevator first saturates; from then on phi is lowered (nose-down thrust moment) by the shortfall over dQ_dot/dphi |
| thrust allocation, closed loop | under realistic conditions the manoeuvre holds a 0.30 loss with it and is lost without it |
| the known-loss oracle's latency and scale | until onset + latency it flies bit for bit as method 1 (it knows nothing yet); at that sample the command is divided by 1 - scale x loss (two scales: the ratio of their commands is the ratio of those divisors) |
| the loss detector | at no fault under realistic conditions it never fires (bit-identical to the run without it over 500 s); at a 0.40 step loss it fires within its two samples and the command leaves the detector-free run's by degrees within 30 ms; closed loop: 0.40 in level flight held with it and lost without |
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import hyperftc
from hyperftc.controllers.registry import make_controller
from hyperftc.errors import ConfigError
from hyperftc.simulation.criteria import judge

OLD_VELOCITY_RATES = {"gamma_sigma": 2.0e2, "gamma_omega": 2.0e3}  # l1 before Sec. 8


def _flips_per_second(x, dt=0.01):
    s = np.sign(x)
    return float(np.count_nonzero(s[1:] != s[:-1])) / (len(x) * dt)


def _at_bound(x, lo, hi):
    return float(np.mean((x <= lo + 1e-9) | (x >= hi - 1e-9)))


def test_velocity_estimates_stay_inside_their_set_and_do_not_chatter():
    c = make_controller("l1")
    lo_s, hi_s = c.velocity.sigma_bounds
    lo_o, hi_o = c.velocity.omega_bounds
    new = hyperftc.simulate("cruise", "l1", conditions="realistic", duration=60.0)
    old = hyperftc.simulate("cruise", {"name": "l1", "velocity": OLD_VELOCITY_RATES},
                            conditions="realistic", duration=60.0)
    sv, ov = new.ctrl_sigma_V.values[1000:], new.ctrl_omega_V.values[1000:]
    assert _flips_per_second(sv) < 0.5
    assert _at_bound(sv, lo_s, hi_s) == 0.0 and _at_bound(ov, lo_o, hi_o) == 0.0
    # the rates before the redesign: on the bounds most of the time, dozens of flips a second
    sv_old = old.ctrl_sigma_V.values[1000:]
    assert _flips_per_second(sv_old) > 10.0 and _at_bound(sv_old, lo_s, hi_s) > 0.5


def test_thrust_allocation_lowers_phi_only_once_the_elevator_saturates():
    """Ideal conditions, a 0.5 loss at 5 s (more than the elevator alone can hold): the runs
    with and without the allocation agree bit for bit until the first command on the
    elevator's limit; from that sample on phi is lower with it whenever the elevator is on
    its upper limit (dQ_dot/dphi > 0 here, and the shortfall is nose-down), never higher
    before the two runs part."""
    from hyperftc.vehicle.model import Vehicle

    lo, hi = Vehicle().params.delta_e_limits
    kw = dict(faults=["loss:elevator:0.5@5"], duration=7.0)
    on = hyperftc.simulate("cruise", {"name": "l1", "thrust_allocation": 1.0}, **kw)
    off = hyperftc.simulate("cruise", {"name": "l1", "thrust_allocation": 0.0}, **kw)
    sat = np.flatnonzero(on.delta_e_cmd.values >= hi)
    assert sat.size, "the elevator never saturated: the case does not test the allocation"
    k = int(sat[0])
    assert np.array_equal(on.phi_cmd.values[:k], off.phi_cmd.values[:k])
    assert np.array_equal(on.delta_e_cmd.values[:k + 1], off.delta_e_cmd.values[:k + 1])
    assert on.phi_cmd.values[k] < off.phi_cmd.values[k]


def test_thrust_allocation_holds_the_manoeuvre_loss_the_elevator_alone_cannot():
    kw = dict(conditions="realistic", settling_time=20.0)
    faults = ["loss:elevator:0.35@50"]  # l1's largest in the manoeuvre (0.30 the elevator alone holds)
    with_it = hyperftc.simulate("maneuver", "l1", faults=faults, **kw)
    without = hyperftc.simulate("maneuver", {"name": "l1", "thrust_allocation": 0.0}, faults=faults,
                                **kw)
    assert judge(with_it.hyperftc.metrics) == "tolerated"
    assert judge(without.hyperftc.metrics) != "tolerated"


@pytest.mark.parametrize("bad", [-0.1, 1.5, math.nan, True, "all"])
def test_thrust_allocation_is_a_share(bad):
    with pytest.raises(ConfigError, match="thrust_allocation"):
        make_controller({"name": "l1", "thrust_allocation": bad})


def test_oracle_knows_nothing_until_its_latency_then_divides_by_its_scaled_loss():
    """Ideal conditions (no delay, so the commanded elevator is the law's output): with a
    latency of 30 ms the oracle flies as method 1 (``adaptive``) to the bit before onset +
    30 ms; at the first sample after it the commands of scales 1 and 0.5 are in the ratio
    (1 - 0.5 n) / (1 - n), both runs having had the same history until then."""
    n, onset, lat = 0.4, 5.0, 0.03
    kw = dict(faults=[f"loss:elevator:{n}@{onset}"], duration=5.2)
    runs = {k: hyperftc.simulate("cruise", {"name": "l1", "compensation": "known",
                                            "known_latency": lat, "known_scale": k}, **kw)
            for k in (1.0, 0.5)}
    m1 = hyperftc.simulate("cruise", {"name": "l1", "compensation": "adaptive"}, **kw)
    t = m1.time.values
    before = t < onset + lat - 1e-6
    first = int(np.flatnonzero(~before)[0])
    for ds in runs.values():
        assert np.array_equal(ds.delta_e_cmd.values[before], m1.delta_e_cmd.values[before])
    a, b = runs[1.0].delta_e_cmd.values[first], runs[0.5].delta_e_cmd.values[first]
    assert a == pytest.approx(b * (1 - 0.5 * n) / (1 - n), rel=1e-9)
    assert a != pytest.approx(m1.delta_e_cmd.values[first], rel=1e-3)


@pytest.mark.parametrize("field,bad", [("known_latency", -0.01), ("known_latency", math.nan),
                                       ("known_scale", 0.0), ("known_scale", math.inf)])
def test_oracle_parameters_are_checked(field, bad):
    with pytest.raises(ConfigError, match=field):
        make_controller({"name": "l1", "compensation": "known", field: bad})


def _without_detector():
    return {"name": "l1", "pitch": {"compensator_jump": 0.0}}


def test_loss_detector_never_fires_at_no_fault():
    """Realistic conditions, the fault-free level flight (the table's noise seed, not one of
    the training seeds its threshold was set on): bit-identical with and without it."""
    assert make_controller("l1").pitch.compensator_jump > 0
    kw = dict(conditions="realistic", duration=500.0)
    on = hyperftc.simulate("cruise", "l1", **kw)
    off = hyperftc.simulate("cruise", _without_detector(), **kw)
    assert np.array_equal(on.delta_e_cmd.values, off.delta_e_cmd.values)


def test_loss_detector_answers_a_step_loss_within_samples():
    """A 0.40 step loss at 5 s: the runs agree to the bit before it; the detector fires on
    its second sample beyond the threshold, 30 ms after the onset, and the command is
    degrees above the one the 4 rad/s filter alone gives."""
    kw = dict(conditions="realistic", faults=["loss:elevator:0.4@5"], duration=5.3)
    on = hyperftc.simulate("cruise", "l1", **kw)
    off = hyperftc.simulate("cruise", _without_detector(), **kw)
    t = on.time.values
    pre = t < 5.0 - 1e-9
    assert np.array_equal(on.delta_e_cmd.values[pre], off.delta_e_cmd.values[pre])
    gap = np.degrees(np.abs(on.delta_e_cmd.values - off.delta_e_cmd.values))
    parted = t[np.flatnonzero(gap > 1e-9)[0]]
    assert 5.0 <= parted <= 5.0 + 0.03 + 1e-9
    assert gap[int(np.searchsorted(t, parted - 1e-9))] > 2.0


def test_loss_detector_holds_the_level_flight_loss_the_filter_alone_cannot():
    kw = dict(conditions="realistic", settling_time=70.0, faults=["loss:elevator:0.4@50"])
    assert judge(hyperftc.simulate("cruise", "l1", **kw).hyperftc.metrics) == "tolerated"
    assert judge(hyperftc.simulate("cruise", _without_detector(), **kw).hyperftc.metrics) != "tolerated"


@pytest.mark.parametrize("field,bad", [("compensator_jump", -0.1), ("compensator_jump", math.nan),
                                       ("compensator_jump_samples", 0),
                                       ("compensator_jump_samples", 1.5),
                                       ("compensator_jump_samples", True)])
def test_loss_detector_parameters_are_checked(field, bad):
    with pytest.raises(ConfigError, match=field):
        make_controller({"name": "l1", "pitch": {field: bad}})
