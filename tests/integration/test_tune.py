"""``ftc tune`` (companion/app/tune.py): the observer's gain rule fed from the connected vehicle.

Against ``ftc sitl`` in a thread (``test_check.py``'s ``sitl`` fixture, 2× real time): our
simulated vehicle serves no PSC_* parameters, so the velocity PI is reported missing (exit 1)
while the position's period is measured; the rule's arithmetic against the configuration it
produced (``configs/control/default.toml [observer.airframes.ardupilot_sitl_quad]``); usage
errors. The real autopilot's answer is in ``tests/ardupilot/test_deploy.py``."""

from __future__ import annotations

import json
import math
import tomllib
from collections import Counter

import pytest

from companion.app.cli import main
from companion.app.tune import Tuning, velocity_pi
from companion.control.controller_config import load_named_control_config
from companion.control.wind_observer import gains_for_sampling
from companion.model.params import config_dir

from .test_check import sitl  # noqa: F401,F811  (the fixture)

CONFIGS = config_dir()


def test_the_rule_from_sitls_values_is_the_configured_ardupilot_sitl_quad() -> None:
    """A 25 Hz position stream and PSC_VELXY_P 2 / PSC_VELXY_I 1 (ArduCopter 4.7's defaults).
    Pass: the printed TOML parses; its [observer.airframes.ardupilot_sitl_quad] and
    [ardupilot_ff] tau_s equal the configured ones (within 1e-3) and its gains are the ones
    the configured observer flies with (relative 1e-3: the printed period has 4 digits)."""
    tuning = Tuning("ardupilot_sitl_quad", 0.1, 0.04, nav_period_s=0.04,
                    psc={"PSC_VELXY_P": 2.0, "PSC_VELXY_I": 1.0})
    printed = tomllib.loads(tuning.toml())
    configured = tomllib.loads((CONFIGS / "control" / "default.toml").read_text())
    rule = configured["observer"]["airframes"]["ardupilot_sitl_quad"]
    mine = printed["observer"]["airframes"]["ardupilot_sitl_quad"]
    for key in ("sample_period_s", "chattering_m_s2", "boundary_layer"):
        assert mine[key] == pytest.approx(rule[key], abs=1e-3), key
    assert printed["ardupilot_ff"]["tau_s"] == pytest.approx(
        configured["ardupilot_ff"]["tau_s"], abs=1e-3)
    flown = load_named_control_config().observer.airframes["ardupilot_sitl_quad"]
    g = gains_for_sampling(flown.sample_period_s, flown.chattering_m_s2)
    assert (tuning.gains.alpha0, tuning.gains.alpha1, tuning.gains.alpha2) == pytest.approx(
        (g.alpha0, g.alpha1, g.alpha2), rel=1e-3)


@pytest.mark.parametrize("hostile", [math.nan, math.inf, -2.0, 1e30])
def test_a_hostile_velocity_gain_is_refused_not_printed(hostile: float) -> None:
    """PSC_VELXY_P from the wire NaN, ∞, negative or 1e30 (any float32 can arrive), PSC_VELXY_I
    never answered. Pass: neither is used (no τ is printed), both are named in ``missing``
    (what makes ``ftc tune`` exit 1) — the P with the value and the allowed range."""
    psc, missing = velocity_pi({"PSC_VELXY_P": hostile}, Counter({"PSC_VELXY_I": 5}))
    assert psc == {}
    assert missing[0].startswith("PSC_VELXY_P: refused") and "[0, 100]" in missing[0]
    assert missing[1] == "PSC_VELXY_I: not reported (5 PARAM_REQUEST_READs)"
    tuning = Tuning("x", 0.1, 0.04, nav_period_s=0.04, psc=psc)
    assert tuning.tau_s is None and "tau_s = " not in tuning.toml()


def test_a_slow_position_stream_lengthens_the_observers_step() -> None:
    """LOCAL_POSITION_NED at 10 Hz under 25 Hz set-points. Pass: the sample period is 0.1 s,
    and the rule's disturbance bound (α2 ∝ L ∝ 1/Δt²) is 6.25× smaller than at 0.04 s."""
    slow = Tuning("x", 0.1, 0.04, nav_period_s=0.1)
    fast = Tuning("x", 0.1, 0.04, nav_period_s=0.04)
    assert slow.sample_period_s == pytest.approx(0.1)
    assert fast.gains.alpha2 / slow.gains.alpha2 == pytest.approx(6.25, rel=1e-9)


def test_on_ftc_sitl_the_position_is_measured_and_the_missing_pi_named(sitl, capsys) -> None:  # noqa: F811
    """``ftc tune`` on our simulated vehicle. Pass: exit 1; LOCAL_POSITION_NED's period
    measured at 25 Hz (± 10 %); PSC_VELXY_P and PSC_VELXY_I named as not reported, on stderr
    too; no tau."""
    url = sitl()
    code = main(["tune", "--connect", url, "--name", "tarot650", "--json", "--timeout", "15",
                 "--window", "2"])
    captured = capsys.readouterr()
    result = json.loads(captured.out.strip().splitlines()[-1])
    assert code == 1
    assert result["nav_period_s"] == pytest.approx(0.04, rel=0.1), result
    assert [m.split(":")[0] for m in result["missing"]] == ["PSC_VELXY_P", "PSC_VELXY_I"]
    assert "PSC_VELXY_P" in captured.err and result["tau_s"] is None


@pytest.mark.parametrize(("argv", "named"), [
    (["--name", "bad name"], "name"),
    (["--name", "x", "--chattering", "20"], "chattering"),
    (["--name", "x", "--window", "30", "--timeout", "10"], "window"),
])
def test_usage_errors_exit_2_naming_the_value(argv, named, capsys) -> None:
    """Pass: exit 2, one line naming what is wrong, nothing connected to (the URL is never
    opened: a closed port would time out, not exit 2 at once)."""
    code = main(["tune", "--connect", "tcp:127.0.0.1:9", *argv])
    err = capsys.readouterr().err
    assert code == 2 and named in err and "Traceback" not in err, err
