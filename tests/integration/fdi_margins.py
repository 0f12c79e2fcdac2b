"""How close a failure-free flight brought the motor FDI to raising an event.

:class:`WatchedFdi` is a :class:`~companion.estimation.motor_fdi.MotorFdi` that, after every
step, records the detectors' signals nearest to their thresholds in a :class:`FdiMargins`
(``configs/fdi/motor.toml`` names the thresholds): the lowest filtered current ratio of a
live ESC (partial level 0.75), the largest model residual significance (min 5 σ), the
candidates the model detector found (fit ≥ 0.8 on a significant residual) and their lowest
estimate, and the longest time either detector kept a motor below the partial level
(persistence 1 s, 0.2 s below the failed level).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from companion.estimation.motor_fault import MotorClassifier, MotorFaultEvent
from companion.estimation.motor_fdi import MotorFdi
from companion.samples import Sample


@dataclass
class FdiMargins:
    """Extremes over one or more flights (module docstring); times in s."""

    current_min_ratio: float = math.inf
    model_max_significance: float = 0.0
    model_candidates: int = 0
    model_min_estimate: float = math.inf
    longest_suspect_s: dict[str, float] = field(
        default_factory=lambda: {"current": 0.0, "model": 0.0})

    def merge(self, other: "FdiMargins") -> None:
        self.current_min_ratio = min(self.current_min_ratio, other.current_min_ratio)
        self.model_max_significance = max(self.model_max_significance,
                                          other.model_max_significance)
        self.model_candidates += other.model_candidates
        self.model_min_estimate = min(self.model_min_estimate, other.model_min_estimate)
        for k, v in other.longest_suspect_s.items():
            self.longest_suspect_s[k] = max(self.longest_suspect_s[k], v)


class WatchedFdi(MotorFdi):
    """:class:`MotorFdi` recording its :class:`FdiMargins` after each step."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.margins = FdiMargins()
        self._weights = 1.0 / np.square(self.config.model.sigma)
        self._suspect_since: dict[tuple[str, int], float] = {}

    def step(self, samples: Sequence[Sample]) -> list[MotorFaultEvent]:
        events = super().step(samples)
        if samples:
            self._observe(max(s.t for s in samples))
        return events

    def _observe(self, t: float) -> None:
        m = self.margins
        for live, estimate in zip(self.current.live, self.current.estimate):
            if live and estimate is not None:
                m.current_min_ratio = min(m.current_min_ratio, estimate)
        r = self.model.residual
        m.model_max_significance = max(m.model_max_significance,
                                       float(np.sqrt(r @ (self._weights * r))))
        if self.model.candidate is not None:
            m.model_candidates += 1
            m.model_min_estimate = min(m.model_min_estimate, self.model.candidate[1])
        for name, classifier in (("current", self.current.classifier),
                                 ("model", self.model.classifier)):
            self._persistence(t, name, classifier)

    def _persistence(self, t: float, name: str, classifier: MotorClassifier) -> None:
        for i in range(self.n_motors):
            key = (name, i)
            if not classifier.suspect(i):
                self._suspect_since.pop(key, None)
                continue
            since = self._suspect_since.setdefault(key, t)
            longest = self.margins.longest_suspect_s
            longest[name] = max(longest[name], t - since)
