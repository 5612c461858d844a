"""A randomisation spec applied to an identified vessel says where it replaces what identification found."""

import json
from pathlib import Path

import pytest

from asvctl.errors import AsvctlWarning
from asvctl.randomize import load_randomization, overridden

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "examples" / "randomize.json"


def test_a_spec_around_the_roboat_on_an_identified_boat_is_named(tmp_path):
    boat = json.loads((ROOT / "examples" / "heavy-boat.json").read_text())
    boat.update(actuation_delay=4, dq22=23.5)  # what identification found on this boat
    (tmp_path / "boat.json").write_text(json.dumps(boat))
    with pytest.warns(AsvctlWarning) as caught:
        spec = load_randomization(SPEC, tmp_path / "boat.json")
    lines = [str(w.message) for w in caught]
    assert len(lines) == 2
    assert any("set actuation_delay in [0, 1] leaves out the vessel file's actuation_delay = 4: 75% of the episodes"
               in line for line in lines)
    assert any("set dq22 in [0, 6] leaves out the vessel file's dq22 = 23.5" in line for line in lines)
    assert overridden(spec, ROOT / "examples" / "heavy-boat.json") == []  # its effects lie inside the ranges


def test_around_randomises_around_whatever_vessel_it_is_applied_to_and_clamps(tmp_path):
    import warnings

    import numpy as np

    from asvctl.model import VesselParams

    spec = load_randomization(ROOT / "examples" / "randomize-relative.json")
    for base in (VesselParams(), VesselParams(thrust_lag=0.25, actuation_delay=3, reverse_efficiency=0.7,
                                              dq22=20.0)):
        rng = np.random.default_rng(0)
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a relative spec overrides nothing: no warning
            draws = [spec.draw(rng, base) for _ in range(2000)]
        lag = np.array([p.thrust_lag for p in draws])
        delay = np.array([p.actuation_delay for p in draws])
        rev = np.array([p.reverse_efficiency for p in draws])
        assert lag.min() >= max(base.thrust_lag - 0.1, 0.0) and lag.max() <= base.thrust_lag + 0.1
        assert set(delay) == {max(base.actuation_delay - 1, 0), base.actuation_delay, base.actuation_delay + 1}
        assert rev.max() <= 1.0 and rev.min() >= base.reverse_efficiency - 0.1
        # the nominal quarter, and (for the Roboat) the clamp at 0 take about half the rest to exactly 0
        if base.thrust_lag == 0:
            assert 0.55 < np.mean(lag == 0.0) < 0.70
        else:
            assert abs(np.median(lag) - base.thrust_lag) < 0.01
        dq = np.array([p.dq22 for p in draws])
        assert (dq == 0).all() if base.dq22 == 0 else (dq.min() >= 0.7 * base.dq22 - 1e-9)
    bad = {"schema": "asvctl.randomize/1", "set": {"thrust_lag": [0, 1]}, "around": {"thrust_lag": [-1, 1]}}
    with pytest.raises(Exception, match="thrust_lag is in both set and around; give it one range"):
        load_randomization(bad)


def test_identified_k_covers_every_effect_identification_estimated(tmp_path):
    import numpy as np

    from asvctl.model import VesselParams, save_vessel

    p = VesselParams(thrust_lag=0.25, reverse_efficiency=0.7, dq22=20.0, actuation_delay=1)
    ident = {"standard_errors": {"m11": 0.2, "m22": 0.5, "m33": 0.05, "d11": 0.3, "d22": 0.5, "d33": 0.05},
             "extra_estimates": {"dq22": {"estimate": 20.0, "standard_error": 2.0}},
             "actuator": {"thrust_lag": {"status": "estimated", "estimate": 0.25, "standard_error": 0.01},
                          "reverse_efficiency": {"status": "estimated", "estimate": 0.7, "standard_error": 0.03},
                          "dead_band": {"status": "not distinguishable from 0", "estimate": 0.0}}}
    save_vessel(tmp_path / "v.json", p, ident)
    spec = load_randomization("identified:2", tmp_path / "v.json")
    assert spec.around == {"dq22": (-4.0, 4.0), "thrust_lag": (-0.02, 0.02), "reverse_efficiency": (-0.06, 0.06)}
    assert spec.scale["m11"] == pytest.approx((1 - 0.4 / 12.0, 1 + 0.4 / 12.0))
    draws = [spec.draw(np.random.default_rng(k), p) for k in range(200)]
    assert all(0.23 <= d.thrust_lag <= 0.27 and d.actuation_delay == 1 and d.dead_band == 0 for d in draws)
