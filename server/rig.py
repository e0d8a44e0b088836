"""The rig's hard limits (server settings) against what runs and live commands ask for.

A run document, a live command or a live limit edit may tighten a rig limit, never loosen
it: a request that tries is a 422 naming its field and the rig limit it would exceed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from engine_core import StagedLimitConfig
from server.errors import Unprocessable
from server.settings import Settings


@dataclass(frozen=True)
class RigLimits:
    """Hard limits of the rig: overspeed trip, fuel-cut speed, dyno current."""

    trip_speed_rpm: float
    fuel_cut_speed_rpm: float
    dyno_current_a: float

    @classmethod
    def from_settings(cls, settings: Settings) -> RigLimits:
        return cls(settings.rig_trip_speed_rpm, settings.rig_fuel_cut_speed_rpm, settings.rig_dyno_current_a)

    def _refuse(self, field: str, value: float, setting: str, limit: float, unit: str) -> None:
        if value > limit:
            raise Unprocessable(
                f"{value:g} {unit} would loosen the rig limit {setting} = {limit:g} {unit}; "
                f"a run or command may only tighten it (at most {limit:g} {unit})",
                field=field,
            )

    def check_run(self, config: Any) -> None:
        """Refuse a run document that loosens a rig limit (any kind with a plant, limits or test limits)."""
        limits = getattr(config, "limits", None)
        if limits is not None:
            self._refuse("limits.overspeed_trip_rpm", limits.overspeed_trip_rpm, "rig_trip_speed_rpm", self.trip_speed_rpm, "rpm")
        plant = getattr(config, "plant", None)
        if plant is not None:
            self._refuse(
                "plant.engine.fuel_cut_speed_rpm",
                plant.engine.fuel_cut_speed_rpm,
                "rig_fuel_cut_speed_rpm",
                self.fuel_cut_speed_rpm,
                "rpm",
            )
            self._refuse("plant.dyno.current_limit_a", plant.dyno.current_limit_a, "rig_dyno_current_a", self.dyno_current_a, "A")
        for k, lim in enumerate(getattr(config, "test_limits", None) or []):
            self.check_limit(lim, field=f"test_limits.{k}.trip")
        initial = getattr(config, "initial", None)
        if initial is not None:
            self._refuse("initial.speed_rpm", initial.speed_rpm, "rig_trip_speed_rpm", self.trip_speed_rpm, "rpm")
        dyno = getattr(config, "dyno", None)
        if dyno is not None and hasattr(dyno, "setpoint_rpm"):
            self._refuse("dyno.setpoint_rpm", dyno.setpoint_rpm, "rig_trip_speed_rpm", self.trip_speed_rpm, "rpm")

    def check_limit(self, limit: StagedLimitConfig, *, field: str = "trip") -> None:
        """Refuse a staged limit whose trip level lies beyond the rig's."""
        if limit.name == "overspeed":
            self._refuse(field, limit.trip, "rig_trip_speed_rpm", self.trip_speed_rpm, "rpm")
        elif limit.name == "dyno_current":
            self._refuse(field, limit.trip, "rig_dyno_current_a", self.dyno_current_a, "A")

    def check_command(self, setpoint_rpm: float | None) -> None:
        """Refuse a live speed setpoint at or beyond the rig's trip speed."""
        if setpoint_rpm is not None:
            self._refuse("setpoint_rpm", setpoint_rpm, "rig_trip_speed_rpm", self.trip_speed_rpm, "rpm")
