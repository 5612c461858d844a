"""Reference trajectories: analytic derivatives against finite differences of the path."""

import numpy as np
import pytest

from asvctl.errors import InputError
from asvctl.model import wrap_angle
from asvctl.trajectories import CCurve, Line, Sinusoid, make_trajectory, trajectory_from_dict

CASES = [Sinusoid(), Sinusoid(amplitude=0.7, wavelength=5, speed=0.3, direction=1.0, x0=2, y0=-1),
         CCurve(), CCurve(radius=2, turn=-1, direction=-2.0), Line(direction=0.5)]


@pytest.mark.parametrize("traj", CASES, ids=lambda t: t.family)
def test_reference_state_matches_finite_differences(traj):
    t = np.linspace(1, 40, 200)
    h = 1e-5
    q = traj(t)
    qp, qm = traj(t + h), traj(t - h)
    vx, vy = (qp[:, 0] - qm[:, 0]) / (2 * h), (qp[:, 1] - qm[:, 1]) / (2 * h)
    np.testing.assert_allclose(q[:, 3], np.hypot(vx, vy), atol=1e-8)  # path speed
    np.testing.assert_allclose(wrap_angle(q[:, 2] - np.arctan2(vy, vx)), 0, atol=1e-8)  # tangent heading
    np.testing.assert_allclose(q[:, 5], wrap_angle(qp[:, 2] - qm[:, 2]) / (2 * h), atol=1e-6)  # yaw rate
    assert np.all(q[:, 4] == 0)


def test_c_curve_curvature_and_default_duration():
    c = CCurve(radius=3.0, speed=0.2)
    np.testing.assert_allclose(c(np.linspace(0, 30, 7))[:, 5], 0.2 / 3.0)
    end = c(c.default_duration)
    np.testing.assert_allclose(end[:2], [0, 6.0], atol=1e-12)  # half circle: diametrically opposite


def test_make_and_round_trip():
    s = make_trajectory("sinusoid", amplitude=2.0)
    assert trajectory_from_dict(s.to_dict()) == s
    r1, r2, r3 = (make_trajectory("random-sinusoid", seed=k) for k in (1, 1, 2))
    assert r1 == r2 and r1 != r3
    with pytest.raises(InputError, match="unknown trajectory 'zigzag'; use one of sinusoid, c-curve, line, random-sinusoid"):
        make_trajectory("zigzag")


@pytest.mark.parametrize("traj", [Sinusoid(direction=2.5, x0=1.0), CCurve(turn=-1.0, direction=-1.0), Line(direction=0.7)],
                         ids=["sinusoid", "c-curve", "line"])
def test_one_time_with_math_equals_the_array_evaluation(traj):
    """The built-in families evaluate one float time with math (the per-step path); same numbers as arrays."""
    t = np.linspace(0.0, 40.0, 81)
    whole = traj(t)
    assert whole.shape == (81, 6) and np.all(whole[:, 4] == 0.0)
    one = np.array([traj(float(ti)) for ti in t])
    np.testing.assert_allclose(one, whole, rtol=0, atol=1e-12)
    assert traj(np.float64(3.0)).shape == (6,) and traj(np.asarray(3.0)).shape == (6,)
    (x, _), _, _ = traj.path(3.0)
    assert type(x) is float  # the math path was taken (NumPy would give a 0-d array or np.float64)
