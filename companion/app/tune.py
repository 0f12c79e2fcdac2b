"""``ftc tune --connect URL --name NAME``: the wind observer's gains and the feed-forward's lag
for the airframe the companion is connected to (issue 18).

This module owns :func:`run_tune` and its result (:class:`Tuning`). The gains come from the
rule of :func:`~companion.control.wind_observer.gains_for_sampling` (Levant's gains for the
largest disturbance bound whose chattering at the control period stays within the allowance)
and ``ardupilot_ff``'s lag from ArduCopter's velocity PI
(:mod:`~companion.control.wind_feedforward`: τ = PSC_VELXY_P / PSC_VELXY_I, the PI's zero).
What the rule needs from the vehicle, measured or read on it:

* the **control period**: the observer is stepped at the companion's set-point rate
  (:attr:`~companion.app.core.CoreConfig.setpoint_hz`, 25 Hz), on the state the link brings;
  its period is the longer of the set-point period and the period of LOCAL_POSITION_NED
  measured over ``window_s`` of the *autopilot's* clock (requested at the rate ``ftc run``
  asks for, :func:`~companion.app.live.streams_for`): a link that delivers the position
  slower than the set-points go out makes the observer's steps longer;
* **PSC_VELXY_P** and **PSC_VELXY_I**, read with PARAM_REQUEST_READ (ArduCopter 4.7 SITL: 2
  and 1, τ = 2 s).

The result is printed as the TOML to put into ``configs/control/default.toml``
(``[observer.airframes.NAME]`` and ``[ardupilot_ff] tau_s``) with the gains, the lag to 90 %
of a 1 m/s² step and the chattering of the rule stepped at that period
(:func:`~companion.control.wind_observer.step_response`). Nothing is written to the vehicle.
A value that could not be measured or read is named in :attr:`Tuning.missing` (``ftc tune``
exits 1); a connection that cannot be opened raises ValueError (exit 2).
"""

from __future__ import annotations

import math
import re
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from companion.app.check import open_within, read_unanswered
from companion.app.core import CoreConfig
from companion.app.live import streams_for
from companion.control.wind_observer import ObserverGains, gains_for_sampling, step_response
from companion.link import ArduPilotLink, load_freshness
from companion.link.validate import param_refusal
from companion.model.params import load_named_vehicle

#: ArduCopter's velocity PI gains the feed-forward's lag is read from
VELOCITY_PI = ("PSC_VELXY_P", "PSC_VELXY_I")
#: the stream whose period bounds the observer's (the position the state is made of)
NAV_MESSAGE = "LOCAL_POSITION_NED"
#: the disturbance step the lag and chattering are reported for (m/s²)
STEP_M_S2 = 1.0
#: an airframe name: a bare TOML key
NAME = re.compile(r"[A-Za-z0-9_-]+")
#: how often an unanswered PARAM_REQUEST_READ is sent again (s), and how many times
READ_RETRY_S, READ_ATTEMPTS = 1.0, 5
#: the values a PSC_VELXY_P / _I from the wire may take to be used (any float32 can arrive;
#: ArduPilot documents 0.1–6 and 0.02–1)
PI_RANGE = (0.0, 100.0)


@dataclass
class Tuning:
    """What :func:`run_tune` measured and the rule's result (module docstring). Periods and
    lags in s, chattering in m/s² peak to peak, τ in s."""

    name: str
    chattering_m_s2: float
    setpoint_period_s: float
    nav_period_s: float | None = None
    psc: dict[str, float] = field(default_factory=dict)
    missing: list[str] = field(default_factory=list)

    @property
    def sample_period_s(self) -> float:
        """The observer's step: the set-point period, or the position's if that is longer."""
        return max(self.setpoint_period_s, self.nav_period_s or 0.0)

    @property
    def gains(self) -> ObserverGains:
        return gains_for_sampling(self.sample_period_s, self.chattering_m_s2)

    @property
    def tau_s(self) -> float | None:
        """ardupilot_ff's lag, PSC_VELXY_P / PSC_VELXY_I (None when unread or I is 0)."""
        p, i = (self.psc.get(n) for n in VELOCITY_PI)
        return None if p is None or not i else p / i

    def step(self) -> tuple[float, float]:
        """(lag to 90 % of a 1 m/s² step, chattering) of the gains at the sample period."""
        return step_response(self.gains, STEP_M_S2, self.sample_period_s)

    def toml(self) -> str:
        """The configs/control/default.toml lines of this tuning."""
        g, (lag, chatter) = self.gains, self.step()
        lines = [f"# ftc tune: {self.name}; LOCAL_POSITION_NED period "
                 f"{_s(self.nav_period_s)}, set-point period {self.setpoint_period_s:g} s; "
                 f"alpha = {g.alpha0:.3f} / {g.alpha1:.3f} / {g.alpha2:.3f}; lag to 90 % of a "
                 f"1 m/s^2 step {lag:.2f} s, chattering {chatter:.3f} m/s^2",
                 f"[observer.airframes.{self.name}]",
                 f"sample_period_s = {self.sample_period_s:.4g}",
                 f"chattering_m_s2 = {self.chattering_m_s2:g}",
                 "boundary_layer = 0.0"]
        tau = self.tau_s
        lines += ["[ardupilot_ff]", f"tau_s = {tau:.3g}" if tau is not None else
                  "# tau_s: PSC_VELXY_P / PSC_VELXY_I not read"]
        return "\n".join(lines) + "\n"

    def to_dict(self) -> dict[str, Any]:
        g, (lag, chatter) = self.gains, self.step()
        return {"name": self.name, "nav_period_s": self.nav_period_s,
                "setpoint_period_s": self.setpoint_period_s,
                "sample_period_s": self.sample_period_s, "chattering_m_s2": self.chattering_m_s2,
                "alpha": [g.alpha0, g.alpha1, g.alpha2], "lag_s": lag,
                "step_chattering_m_s2": chatter, "psc": self.psc, "tau_s": self.tau_s,
                "missing": self.missing}


def _s(value: float | None) -> str:
    return "not measured" if value is None else f"{value:.4f} s"


def run_tune(url: str, name: str, vehicle_name: str = "tarot650", *,
             chattering_m_s2: float = 0.1, timeout_s: float = 20.0, window_s: float = 3.0,
             wall: Callable[[], float] = time.monotonic,
             sleep: Callable[[float], None] = time.sleep) -> Tuning:
    """Connect to ``url`` as ``vehicle_name``'s companion, measure LOCAL_POSITION_NED's period
    over ``window_s`` autopilot seconds and read PSC_VELXY_P/I, all within ``timeout_s`` wall
    seconds; the :class:`Tuning` for ``[observer.airframes.NAME]`` (module docstring).
    ValueError for a bad window, chattering or URL."""
    if not (math.isfinite(timeout_s) and 0 < window_s < timeout_s):
        raise ValueError(f"window {window_s:g} s and timeout {timeout_s:g} s: need "
                         "0 < window < timeout")
    if not NAME.fullmatch(name):
        raise ValueError(f"name {name!r}: letters, digits, '_' and '-' only (a TOML key)")
    if not (math.isfinite(chattering_m_s2) and 0 < chattering_m_s2 <= 10):
        raise ValueError(f"chattering {chattering_m_s2:g} m/s^2 is outside (0, 10]")
    vehicle = load_named_vehicle(vehicle_name)
    tuning = Tuning(name, chattering_m_s2, 1.0 / CoreConfig().setpoint_hz)
    stamps: list[float] = []                         # LOCAL_POSITION_NED time_boot_ms, s

    def observe(_now_s: float, msg: Any) -> None:
        if msg.get_type() == NAV_MESSAGE:
            stamps.append(msg.time_boot_ms / 1e3)

    started = wall()
    link = ArduPilotLink(open_within(url, timeout_s), servo_map=vehicle.servo_map,
                         freshness=load_freshness(), observer=observe)
    link.request_streams(streams_for(vehicle.n_motors))
    reads: Counter[str] = Counter()        # PARAM_REQUEST_READs sent per name
    next_read = -math.inf
    try:
        while (now := wall() - started) < timeout_s and link.closed is None:
            link.poll(now)
            if link.autopilot is not None and now >= next_read:
                read_unanswered(link, VELOCITY_PI, reads, READ_ATTEMPTS)
                next_read = now + READ_RETRY_S
            measured = len(stamps) >= 2 and stamps[-1] - stamps[0] >= window_s
            read = all(n in link.params or reads[n] >= READ_ATTEMPTS for n in VELOCITY_PI)
            if measured and read and (all(n in link.params for n in VELOCITY_PI)
                                      or now >= next_read):   # the last read had its second
                break
            sleep(0.005)
    finally:
        link.close()
    span = stamps[-1] - stamps[0] if len(stamps) >= 2 else 0.0
    if span >= window_s:
        tuning.nav_period_s = span / (len(stamps) - 1)
    else:
        tuning.missing.append(f"{NAV_MESSAGE}: {len(stamps)} in {span:.2f} autopilot s "
                              f"(need {window_s:g} s of it)")
    tuning.psc, unusable = velocity_pi(link.params, reads)
    tuning.missing += unusable
    return tuning


def velocity_pi(params: Mapping[str, float], reads: Counter[str]
                ) -> tuple[dict[str, float], list[str]]:
    """(the PSC_VELXY_P/I values usable, one line per one that is not: never reported in
    ``reads[name]`` PARAM_REQUEST_READs, or reported outside :data:`PI_RANGE` — NaN, ∞, < 0)."""
    usable: dict[str, float] = {}
    missing: list[str] = []
    for name in VELOCITY_PI:
        if name not in params:
            missing.append(f"{name}: not reported ({reads[name]} PARAM_REQUEST_READs)")
        elif (why := param_refusal(params[name], *PI_RANGE, False)) is not None:
            missing.append(f"{name}: refused, {why}")
        else:
            usable[name] = params[name]
    return usable, missing
