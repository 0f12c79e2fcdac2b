"""The geodetic origin of the local NED frame, the one type both sides use.

:class:`GeodeticOrigin` is home: WGS-84 latitude/longitude (deg) and altitude (m, the GNSS
altitude's datum: MSL for ArduPilot and this simulator). It converts between geodetic
coordinates and NED metres about itself (``pymap3d``, WGS-84, SPEC §1 frames) and says whether
it is a usable origin at all (finite, |lat| ≤ 90°, |lon| ≤ 180°) — the one place that rule
lives: the link refuses an origin that breaks it (:func:`companion.link.validate.origin_refusal`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymap3d


@dataclass(frozen=True, slots=True)
class GeodeticOrigin:
    """The origin of the local NED frame: WGS-84 latitude/longitude (deg), altitude (m)."""

    lat_deg: float
    lon_deg: float
    alt_m: float

    def problem(self) -> tuple[str, str] | None:
        """Why this is not a point on Earth, as (``"nan"`` | ``"range"``, a sentence): a
        non-finite coordinate, or latitude / longitude outside ±90° / ±180°; None when it is."""
        values = (self.lat_deg, self.lon_deg, self.alt_m)
        if not all(map(math.isfinite, values)):
            return "nan", f"non-finite coordinates {values}"
        if abs(self.lat_deg) > 90.0 or abs(self.lon_deg) > 180.0:
            return "range", (f"latitude {self.lat_deg:g}° / longitude {self.lon_deg:g}° outside "
                             "±90° / ±180°")
        return None

    def to_ned(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """The geodetic point (deg, deg, m) as north, east, down (m) about this origin."""
        n, e, d = pymap3d.geodetic2ned(lat_deg, lon_deg, alt_m,
                                       self.lat_deg, self.lon_deg, self.alt_m)
        return float(n), float(e), float(d)

    def to_geodetic(self, north: float, east: float, down: float) -> tuple[float, float, float]:
        """North, east, down (m) about this origin as latitude, longitude (deg), altitude (m);
        a non-finite input gives NaN, quietly."""
        with np.errstate(invalid="ignore", over="ignore"):
            lat, lon, alt = pymap3d.ned2geodetic(north, east, down,
                                                 self.lat_deg, self.lon_deg, self.alt_m)
        return float(lat), float(lon), float(alt)
