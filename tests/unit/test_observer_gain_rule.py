"""The observer's gains for an airframe (companion/control/wind_observer.py, issue 18): Levant's
gains from L, the two consequences the rule rests on (lag ∝ √(Δb/L), chattering ∝ L·Δt²),
the rule itself and its per-airframe use in configs/control/default.toml."""

from __future__ import annotations

import math
import re

import pytest

from companion.app.core import CoreConfig
from companion.config import ConfigError
from companion.control.controller_config import (
    build_position_controller, build_wind_observer, load_control_config,
    load_named_control_config)
from companion.control.wind_observer import (
    ObserverGains, gains_for_sampling, levant_gains, step_response)
from companion.model.params import config_dir, load_named_vehicle

TABLE_4_2_X = ObserverGains(1.0, 0.5, 0.05)


def test_levant_gains_scale_with_the_lipschitz_constant() -> None:
    """α0 = 2·L^⅓, α1 = 1.5·L^½, α2 = 1.1·L (Levant 2003), to 1e-12, for L = 1 and 8."""
    assert levant_gains(1.0) == pytest.approx(ObserverGains(2.0, 1.5, 1.1), abs=1e-12)
    g = levant_gains(8.0)
    assert (g.alpha0, g.alpha1, g.alpha2) == pytest.approx((4.0, 1.5 * math.sqrt(8.0), 8.8),
                                                           abs=1e-12)


def test_lag_to_a_step_grows_as_the_root_of_step_over_l() -> None:
    """Homogeneity of eq 4.23's error system (nearly continuous, Δt = 1 ms): quadrupling L
    halves the lag to the same 1 m/s² step, and quadrupling the step doubles it (each ratio
    within 10 % of 2)."""
    lag_1 = step_response(levant_gains(1.0), 1.0, 1e-3)[0]
    lag_4 = step_response(levant_gains(4.0), 1.0, 1e-3)[0]
    lag_big = step_response(levant_gains(1.0), 4.0, 1e-3)[0]
    assert lag_1 / lag_4 == pytest.approx(2.0, rel=0.1)
    assert lag_big / lag_1 == pytest.approx(2.0, rel=0.1)


@pytest.mark.parametrize("dt", [0.02, 0.04])
@pytest.mark.parametrize("chattering", [0.05, 0.2])
def test_rule_gives_the_chattering_asked_for(dt: float, chattering: float) -> None:
    """gains_for_sampling(Δt, A): stepped at Δt, the estimate of a 1 m/s² step chatters
    A ± 15 % peak to peak once caught (chattering ∝ L·Δt², calibrated at 10 ms only)."""
    _, measured = step_response(gains_for_sampling(dt, chattering), 1.0, dt)
    assert measured == pytest.approx(chattering, rel=0.15)


def test_the_sitl_quads_observer_catches_a_gust_three_times_faster_than_table_4_2() -> None:
    """The ardupilot_sitl_quad's rule (25 Hz, 0.1 m/s²): lag to 10 % of a 1 m/s² step (a
    3 m/s gust on the 3 kg quad) ≤ 1/3 of Table 4.2's x gains at the same rate, chattering
    ≤ 0.115 m/s² peak to peak (0.35 N)."""
    rule = load_named_control_config().observer.airframes["ardupilot_sitl_quad"]
    gains = gains_for_sampling(rule.sample_period_s, rule.chattering_m_s2)
    lag, chatter = step_response(gains, 1.0, rule.sample_period_s, rule.boundary_layer)
    lag_table, _ = step_response(TABLE_4_2_X, 1.0, rule.sample_period_s, 0.01)
    assert lag <= lag_table / 3.0, (lag, lag_table)
    assert chatter <= 0.115


def test_airframe_rule_applies_to_its_vehicle_only() -> None:
    """build_wind_observer with the airframe rule (ardupilot_ff's): ardupilot_sitl_quad gets
    the rule's gains on both axes; without it (obs_sta's) and for the lockstep vehicles Table
    4.2 (so the golden lockstep flights are unchanged); the rule's period is the core's
    set-point period."""
    config = load_named_control_config()
    rule = config.observer.airframes["ardupilot_sitl_quad"]
    assert rule.sample_period_s == pytest.approx(1.0 / CoreConfig().setpoint_hz, abs=1e-12)
    quad = load_named_vehicle("ardupilot_sitl_quad")
    ours = build_wind_observer(quad, config, airframe_rule=True)
    want = gains_for_sampling(rule.sample_period_s, rule.chattering_m_s2)
    for axis in (ours._x, ours._y):
        assert (axis.a0, axis.a1, axis.a2) == (want.alpha0, want.alpha1, want.alpha2)
    assert build_wind_observer(quad, config)._x.a2 == 0.05
    for name in ("dji_s500", "tarot650"):
        table = build_wind_observer(load_named_vehicle(name), config, airframe_rule=True)
        assert (table._x.a0, table._x.a1, table._x.a2) == (1.0, 0.5, 0.05)
        assert (table._y.a1, table._y.a2) == (0.4, 0.045)


def test_bad_rule_value_names_file_key_and_range(write_toml) -> None:
    """A chattering of 0 in [observer.airframes.NAME] is a ConfigError naming the file, the
    dotted key and the range (0.0, 10.0]."""
    text = (config_dir() / "control" / "default.toml").read_text()
    text, n = re.subn(r"^chattering_m_s2 = 0\.1", "chattering_m_s2 = 0", text, flags=re.M)
    assert n == 1
    path = write_toml(text)
    with pytest.raises(ConfigError) as err:
        load_control_config(path)
    message = str(err.value)
    assert str(path) in message and "observer.airframes.ardupilot_sitl_quad.chattering_m_s2" \
        in message and "(0.0, 10.0]" in message


def test_obs_sta_takes_the_rule_only_with_the_measured_input(write_toml) -> None:
    """[observer.airframes.NAME] obs_sta_input: "measured" gives obs_sta that input and the
    rule's gains; absent (the shipped file), obs_sta keeps [obs_sta]'s input ("commanded")
    and Table 4.2; another word is a ConfigError naming the key and the allowed inputs."""
    quad = load_named_vehicle("ardupilot_sitl_quad")
    shipped = build_position_controller("obs_sta", quad, load_named_control_config())
    assert shipped.observer_input == "commanded" and shipped.observer._x.a2 == 0.05
    text = (config_dir() / "control" / "default.toml").read_text()
    anchor = "[observer.airframes.ardupilot_sitl_quad]\n"
    assert anchor in text
    measured = load_control_config(write_toml(text.replace(
        anchor, anchor + 'obs_sta_input = "measured"\n'), "measured.toml"))
    law = build_position_controller("obs_sta", quad, measured)
    rule = measured.observer.airframes["ardupilot_sitl_quad"]
    assert law.observer_input == "measured"
    assert law.observer._x.a2 == gains_for_sampling(rule.sample_period_s,
                                                    rule.chattering_m_s2).alpha2
    with pytest.raises(ConfigError) as err:
        load_control_config(write_toml(text.replace(anchor, anchor + 'obs_sta_input = "guess"\n')))
    assert "observer.airframes.ardupilot_sitl_quad.obs_sta_input" in str(err.value)
    assert "commanded, achieved, measured" in str(err.value)
