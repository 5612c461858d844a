"""The NMPC takes the estimator's disturbance forecast over its horizon (``ControlContext.forecast``)."""

import numpy as np
import pytest

from asvctl.controllers import ControlContext, make_controller
from asvctl.model import VesselParams, thrust_to_tau
from asvctl.trajectories import make_trajectory

LINE = make_trajectory("line")


def _first_surge_force(forecast, solver: str = "rti") -> float:
    """The surge force [N] of the first command of the estimator-fed offset-free NMPC, on the line's start."""
    ctrl = make_controller("nmpc-offset-free", disturbance_source="estimator", solver=solver)
    p = VesselParams()
    ctrl.reset(ControlContext(p, LINE, 0.1, 0, disturbance=lambda: forecast(1)[:, 0], forecast=forecast))
    f = ctrl.act(0.0, LINE(0.0))
    return float(thrust_to_tau(*f, p)[0])


def _ramp(n: int) -> np.ndarray:
    """A surge push that is 0 now and grows to 2 N over 2 s."""
    out = np.zeros((3, n))
    out[0] = np.minimum(np.arange(n) * 0.1, 2.0)
    return out


@pytest.mark.parametrize("solver", ["rti", "sqp-rti"])
def test_a_constant_forecast_is_the_disturbance_itself(solver):
    """A forecast that holds the estimate (any random-walk estimator's) gives exactly the command of the
    disturbance alone; a push forecast ahead makes the NMPC brake before it comes."""
    const = _first_surge_force(lambda n: np.repeat(np.array([[0.5], [0.0], [0.0]]), n, axis=1), solver)
    alone = make_controller("nmpc-offset-free", disturbance_source="estimator", solver=solver)
    alone.reset(ControlContext(VesselParams(), LINE, 0.1, 0, disturbance=lambda: np.array([0.5, 0.0, 0.0])))
    assert const == thrust_to_tau(*alone.act(0.0, LINE(0.0)), VesselParams())[0]
    ahead, none = _first_surge_force(_ramp, solver), _first_surge_force(lambda n: np.zeros((3, n)), solver)
    assert ahead < none - 0.05  # the push to come is met with less forward thrust now
