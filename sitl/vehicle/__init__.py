"""Our simulated ArduCopter: the ArduPilot-compatible vehicle that ``ftc sitl`` puts behind MAVLink.

This package's inner loops behave like ArduCopter 4.5–4.7's: :mod:`.attitude_control`
(AC_AttitudeControl), :mod:`.position_control` (AC_PosControl) and :mod:`.mixer`
(AP_MotorsMatrix). Their gains and settings live in one file, ``configs/ardupilot/gains.toml``:
a ``[defaults.SECTION]`` table holding ArduCopter's parameter defaults and, per vehicle,
``[vehicles.NAME.SECTION]`` tables overriding some of them. This module owns reading that
file: :func:`gains_section` returns one section of one vehicle, defaults and overrides layered,
with every error naming the file and the key where the bad value sits.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from companion.config import ConfigError, ConfigTable, load_toml
from companion.model.params import config_dir


def gains_path() -> Path:
    """``configs/ardupilot/gains.toml`` (under ``$FTC_CONFIG_DIR`` when that is set)."""
    return config_dir() / "ardupilot" / "gains.toml"


class GainsSection:
    """One section (e.g. ``attitude``) of one vehicle: its override table over the defaults.

    The accessors are :class:`companion.config.ConfigTable`'s; a key is read from
    ``vehicles.NAME.SECTION`` when the vehicle overrides it, else from ``defaults.SECTION``, so
    an error names the table the bad value is in. An override of a key that has no default is an
    unknown key (a typo), like a default that is never read.
    """

    def __init__(self, defaults: ConfigTable, override: ConfigTable | None) -> None:
        self._defaults = defaults
        self._override = override
        self._read: set[str] = set()

    def _table(self, key: str) -> ConfigTable:
        self._read.add(key)
        if self._override is not None and self._override.has(key):
            return self._override
        return self._defaults

    def number(self, key: str, lo: float | None = None, hi: float | None = None,
               **kwargs: Any) -> float:
        return self._table(key).number(key, lo, hi, **kwargs)

    def integer(self, key: str, lo: int | None = None, hi: int | None = None) -> int:
        return self._table(key).integer(key, lo, hi)

    def string(self, key: str, choices: tuple[str, ...] | None = None) -> str:
        return self._table(key).string(key, choices)

    def boolean(self, key: str) -> bool:
        return self._table(key).boolean(key)

    def error(self, key: str, message: str) -> ConfigError:
        """A :class:`ConfigError` naming ``key`` in the table its value was read from."""
        return self._table(key).error(key, message)

    def finish(self) -> None:
        """Reject overrides without a default and keys of either layer that were never read."""
        layers = [self._defaults] if self._override is None else [self._override, self._defaults]
        for table in layers:
            for key in sorted(table.keys()):
                if key not in self._read or (table is self._override
                                              and not self._defaults.has(key)):
                    raise table.error(key, "unknown key (misspelt or misplaced?)")


def gains_section(vehicle: str, section: str, path: str | Path | None = None) -> GainsSection:
    """Section ``section`` of vehicle ``vehicle`` from the gains file (default :func:`gains_path`)."""
    root = load_toml(gains_path() if path is None else path)
    defaults = root.section("defaults")
    vehicles = root.section("vehicles")
    if not vehicles.has(vehicle):
        raise vehicles.error(vehicle, "no such vehicle in the gains file")
    vehicle_table = vehicles.section(vehicle)
    section_defaults = defaults.section(section)
    override = vehicle_table.table(section, optional=True)
    return GainsSection(section_defaults, override)
