"""Tracking is invariant to the reference's direction: every controller, every quadrant, across ±pi.

In calm water the vessel model is invariant under rotation of the inertial frame, so a
controller that handles the heading correctly tracks a sinusoid heading west exactly as
well as one heading east. Measurement noise (even 1e-6) makes the measured heading arrive
wrapped to [-pi, pi), which is what exposes a controller that differences raw angles.
"""

from __future__ import annotations

import math

import pytest

from asvctl.controllers import make_controller
from asvctl.disturbances import SCENARIOS
from asvctl.evaluate import metrics, run_tracking
from asvctl.trajectories import CCurve, Sinusoid

NOISY = SCENARIOS["calm"].with_noise(1e-6)
# east, north, west (the reference heading oscillates across +-pi), south, and just short of west
DIRECTIONS = (0.0, math.pi / 2, math.pi, -math.pi / 2, 3.0)


@pytest.mark.parametrize("name", ["pid", "nmpc", "nmpc-offset-free", "drl"])
def test_error_does_not_depend_on_direction(name):
    errors = {}
    for d in DIRECTIONS:
        log = run_tracking(make_controller(name), Sinusoid(direction=d), scenario=NOISY, seed=0, duration=25)
        errors[d] = metrics(log.data).mean_error
    east = errors[0.0]
    for d, e in errors.items():
        assert abs(e - east) <= 0.1 * east + 2e-4, (name, d, errors)


@pytest.mark.parametrize("name", ["pid", "nmpc", "nmpc-offset-free", "drl"])
def test_half_circle_through_pi(name):
    """A c-curve starting north and turning left passes psi = pi halfway; compare with one turning through 0."""
    through_pi = run_tracking(make_controller(name), CCurve(direction=math.pi / 2), scenario=NOISY, seed=0)
    through_0 = run_tracking(make_controller(name), CCurve(direction=-math.pi / 2), scenario=NOISY, seed=0)
    assert through_pi.data["psi_ref"].abs().max() > 3.1  # the reference really crosses +-pi
    a, b = metrics(through_pi.data).mean_error, metrics(through_0.data).mean_error
    assert abs(a - b) <= 0.1 * b + 2e-4, (name, a, b)
