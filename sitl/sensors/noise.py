"""Sensor noise processes, drawn in blocks so the 400 Hz sensors cost no per-sample RNG call.

Each process owns nothing but rows of noise from the ``numpy.random.Generator`` it is given (one
generator per sensor, so a sensor's stream depends only on its seed and its own calls).
Standard-normal rows are drawn ``rows`` at a time, pre-scaled, and handed out one per
:meth:`NoiseBlock.next` call; the same seed and call sequence give bit-identical values.

* :class:`NoiseBlock` — white Gaussian noise, per-component standard deviation ``std``;
* :class:`RandomWalk` — a discrete Wiener process (bias instability, slow drift);
* :class:`GaussMarkov` — a first-order Gauss–Markov process (correlated GPS error).

Values returned by ``next()`` (or ``next_values()``, the same row as floats) must not be
modified: add them into a fresh array.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

BLOCK_ROWS = 4096
"""Rows drawn per refill: one refill every ~10 s of a 400 Hz IMU."""


class NoiseBlock:
    """White Gaussian noise: each ``next()`` is a new independent row ``std ⊙ N(0, I)``."""

    def __init__(self, rng: np.random.Generator, std: ArrayLike, rows: int = BLOCK_ROWS) -> None:
        self._rng = rng
        self._std = np.array(std, dtype=float).ravel()
        self._rows = rows
        self._block = self._draw()
        self._block_values: list[list[float]] | None = None   # the block as floats, when asked
        self._i = 0

    def _draw(self) -> np.ndarray:
        """The next ``rows × dim`` block of values."""
        block = self._rng.standard_normal((self._rows, self._std.size)) * self._std
        block.flags.writeable = False
        return block

    def _advance(self) -> int:
        """The index of the next row in :attr:`_block`, drawing a new block when it is used up."""
        i = self._i
        if i == self._rows:
            self._block = self._draw()
            self._block_values = None
            i = 0
        self._i = i + 1
        return i

    def next(self) -> np.ndarray:
        """The next row (read-only, shape ``(dim,)``)."""
        i = self._advance()          # first: it may replace the block
        return self._block[i]

    def next_values(self) -> list[float]:
        """The next row as plain floats: the values :meth:`next` would give, in the same
        stream, for a sensor sampled at 400 Hz whose few additions cost less on floats than a
        numpy call (the block is converted once, on first use). Do not modify the list."""
        i = self._advance()
        if self._block_values is None:
            self._block_values = self._block.tolist()
        return self._block_values[i]


class RandomWalk(NoiseBlock):
    """``x_k = x_0 + Σ_{j=1..k} step_std ⊙ w_j``: ``next()`` is x_1, x_2, ... (w_j ~ N(0, I)).

    For a continuous random walk of intensity K (units/√s) sampled every Δt, ``step_std`` is
    ``K·√Δt``, so the standard deviation of ``x_k − x_0`` grows as ``K·√(k·Δt)``.
    """

    def __init__(self, rng: np.random.Generator, initial: ArrayLike, step_std: ArrayLike,
                 rows: int = BLOCK_ROWS) -> None:
        self._value = np.array(initial, dtype=float).ravel()
        super().__init__(rng, step_std, rows)

    def _draw(self) -> np.ndarray:
        walk = self._value + np.cumsum(super()._draw(), axis=0)
        walk.flags.writeable = False
        self._value = walk[-1]
        return walk


class GaussMarkov:
    """First-order Gauss–Markov process of stationary std ``std`` and correlation time ``tau_s``.

    ``x_{k+1} = a·x_k + std·√(1 − a²)·w_k`` with ``a = exp(−dt_s/tau_s)``: the exact
    discretisation of ``ẋ = −x/τ + noise`` sampled every ``dt_s``. It starts in its stationary
    distribution, ``x_0 ~ N(0, std²)``, so its statistics do not depend on time.
    """

    def __init__(self, rng: np.random.Generator, std: ArrayLike, tau_s: float,
                 dt_s: float) -> None:
        std = np.array(std, dtype=float).ravel()
        self._a = math.exp(-dt_s / tau_s)
        self._value = std * rng.standard_normal(std.size)
        self._drive = NoiseBlock(rng, std * math.sqrt(1.0 - self._a * self._a))

    def next(self) -> np.ndarray:
        """The next value (shape ``(dim,)``; the process keeps it as its state: do not modify)."""
        self._value = self._a * self._value + self._drive.next()
        return self._value
