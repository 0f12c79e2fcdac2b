"""The dynamic model (B3) weights each motor by the motor FDI's effectiveness estimate (eq 1.1,
``F_i ← l_i·F_i``), which the perception takes through ``Perception.set_motor_effectiveness``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.estimation.dynamic_model import DynamicModel
from companion.estimation.filter_config import load_named_filter_config
from companion.estimation.perception import Perception
from companion.estimation.perception_config import load_named_perception_config
from companion.model.geodesy import GeodeticOrigin
from companion.model.params import load_named_vehicle

X8 = load_named_vehicle("modulo_x8")
FILTERS = load_named_filter_config()
POSE = (0.0, 0.0, -3.0, 0.0, 0.0, 0.0)   # NED m, rad: 3 m up, level
DT = 0.02                                 # one perception cycle at 50 Hz, s


def predict(pwm: tuple[float, ...], effectiveness: tuple[float, ...] | None, steps: int = 25):
    """The DM's pose (NED m, rad) after ``steps`` one-step predictions from ``POSE`` under
    ``pwm`` (µs), each from its own previous prediction (no voter to pull it back), with the
    given motor effectiveness (None: the default, every motor healthy)."""
    dm = DynamicModel(X8, FILTERS.dynamic_model, POSE, pwm)
    if effectiveness is not None:
        dm.set_effectiveness(effectiveness)
    pose = np.array(POSE)
    for _ in range(steps):
        pose = dm.predict(pose, pwm, DT)
    return pose


def test_a_failed_motor_driven_to_saturation_predicts_as_that_motor_stopped() -> None:
    """Motor 8 dead (l = 0) while the autopilot drives it at 1900 µs, the others at 1600 µs:
    0.5 s of predictions equal those with motor 8 stopped at 1000 µs (to 1e-12 m / rad), where
    the same commands on a healthy model roll or pitch it by more than 5° — the DM resets of a
    real ArduPilot log after a motor failure."""
    driven = (1600.0,) * 7 + (1900.0,)
    stopped = (1600.0,) * 7 + (X8.rotor.pwm_min_us,)
    dead8 = (1.0,) * 7 + (0.0,)
    weighted = predict(driven, dead8)
    np.testing.assert_allclose(weighted, predict(stopped, None), rtol=0.0, atol=1e-12)
    unweighted = predict(driven, None)
    assert max(abs(unweighted[3]), abs(unweighted[4])) > math.radians(5.0), unweighted


def test_a_partial_loss_scales_the_motor_thrust() -> None:
    """Every motor at l = 0.5, each commanded for twice its hover thrust: after 0.5 s the DM's
    altitude is within 1 mm of a healthy DM's under the hover command, which hovers (< 1 mm
    drift); unweighted, the doubled command climbs by more than 0.5 m."""
    hover = tuple(X8.hover_pwm_us())
    doubled = tuple(X8.rotor.pwm_for_thrust(2.0 * X8.rotor.thrust_n(p)) for p in hover)
    half = predict(doubled, (0.5,) * 8)
    healthy = predict(hover, None)
    assert abs(healthy[2] - POSE[2]) < 1e-3
    assert half[2] == pytest.approx(healthy[2], abs=1e-3)
    assert POSE[2] - predict(doubled, None)[2] > 0.5


@pytest.mark.parametrize("bad", [(1.0,) * 7, (1.0,) * 7 + (1.5,), (1.0,) * 7 + (-0.1,),
                                 (1.0,) * 7 + (math.nan,)])
def test_bad_effectiveness_is_refused_and_leaves_the_model_unchanged(bad) -> None:
    """A wrong count, a value outside [0, 1] or NaN: ValueError, the model keeps its values."""
    dm = DynamicModel(X8, FILTERS.dynamic_model, POSE)
    with pytest.raises(ValueError):
        dm.set_effectiveness(bad)
    assert dm.effectiveness == (1.0,) * 8


def test_perception_passes_the_effectiveness_to_its_dynamic_model() -> None:
    """``Perception.set_motor_effectiveness`` is what the DM applies from the next cycle."""
    perception = Perception(X8, load_named_perception_config(), FILTERS,
                            GeodeticOrigin(49.4, 2.8, 40.0), 0.0, pose=POSE)
    dead = (1.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.4)
    perception.set_motor_effectiveness(dead)
    assert perception.dm.effectiveness == dead
