"""Island 2: the four ownship configurations, their performance and safety envelopes."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from uamcas_mav.islands.reader import Table, load_toml

CONFIGURATION_NAMES = ("multicopter", "lift_cruise", "tilt_rotor", "vectored_thrust")
G_M_S2 = 9.80665

# Threat levels, ordered so that a larger number is more urgent.
NONE, CAUTION, WARNING, COLLISION = 0, 1, 2, 3


@dataclass(frozen=True)
class Envelope:
    """Cylinders around the ownship: radius and vertical half-height per level.

    ``concentric``: circles centred on the ownship (the paper). ``intersecting`` (the earlier
    UAM-CAS work's proposal for forward flight): each level is the union of two intersecting circles
    of its radius, one centred on the ownship and one ``forward_shift`` radii ahead along its ground
    track — the same width abeam, reaching farther ahead, as far behind.
    """

    shape: Literal["concentric", "intersecting"]
    caution_m: float
    warning_m: float
    collision_m: float
    caution_half_height_m: float
    warning_half_height_m: float
    collision_half_height_m: float
    forward_shift: float = 0.0  # intersecting: the second circle's centre, in radii ahead
    _radii_ascending: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _half_heights_ascending: NDArray[np.float64] = field(init=False, repr=False, compare=False)

    @property
    def caution_reach_m(self) -> float:
        """The farthest horizontal distance the caution envelope reaches (ahead, when intersecting)."""
        return self.caution_m * (1.0 + self.forward_shift)

    def levels(
        self,
        horizontal_m: NDArray[np.float64],
        vertical_m: NDArray[np.float64],
        ahead_m: NDArray[np.float64] | None = None,
    ) -> NDArray[np.int64]:
        """Innermost envelope each point is inside (NONE..COLLISION), vectorised.

        The envelopes are nested (checked on load): a point is inside level k when both its
        horizontal and vertical distance are within level k's, so the level is 3 minus the larger
        of the two counts of radii (ascending) that the distances exceed. ``ahead_m`` (the point's
        distance ahead along the ownship's ground track) is what the intersecting shape needs: a
        point is within radius R of the forward circle when h^2 - 2 a s R + s^2 R^2 <= R^2, so its
        distance to that circle's centre, measured in radii, counts like h does for the other.
        """
        if self.shape == "intersecting" and ahead_m is not None and self.forward_shift > 0:
            outside_h = np.minimum(
                self._radii_ascending.searchsorted(horizontal_m), self._outside_forward(horizontal_m, ahead_m)
            )
        else:
            outside_h = self._radii_ascending.searchsorted(horizontal_m)  # radii strictly below h
        outside_v = self._half_heights_ascending.searchsorted(np.abs(vertical_m))
        return 3 - np.maximum(outside_h, outside_v)

    def _outside_forward(self, h: NDArray[np.float64], a: NDArray[np.float64]) -> NDArray[np.int64]:
        """How many radii (ascending) each point is outside of, for the circles ahead."""
        r = self._radii_ascending[:, None]
        sr = self.forward_shift * r
        inside = h[None, :] ** 2 - 2.0 * a[None, :] * sr + sr**2 <= r**2  # (3 levels, n)
        return (~inside).sum(axis=0) if inside.size else np.zeros(0, np.int64)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_radii_ascending", np.array([self.collision_m, self.warning_m, self.caution_m]))
        object.__setattr__(
            self,
            "_half_heights_ascending",
            np.array([self.collision_half_height_m, self.warning_half_height_m, self.caution_half_height_m]),
        )


AIR_DENSITY_KG_M3 = 1.225  # ISA sea level (the routes are at 750-800 m AMSL: 7 % less; a proxy)


@dataclass(frozen=True)
class Power:
    """An energy proxy (docs/campaign.md): hover by momentum theory, cruise by lift over drag.

    hover P = (m g)^1.5 / sqrt(2 rho A) / FM; cruise P = m g V / (L/D) / eta. The airframe numbers
    are stated assumptions in the island file, not makers' data.
    """

    mass_kg: float
    disk_area_m2: float
    figure_of_merit: float
    lift_to_drag: float
    propulsive_efficiency: float

    def hover_kw(self) -> float:
        w = self.mass_kg * G_M_S2
        return w**1.5 / math.sqrt(2.0 * AIR_DENSITY_KG_M3 * self.disk_area_m2) / self.figure_of_merit / 1000.0

    def cruise_kw(self, speed_m_s: float) -> float:
        return self.mass_kg * G_M_S2 * speed_m_s / self.lift_to_drag / self.propulsive_efficiency / 1000.0

    def energy_kwh(self, vertical_s: float, forward_s: float, cruise_m_s: float) -> float:
        """Hover power for the time in vertical flight (take-off, hover, landing), cruise power for the rest."""
        return (self.hover_kw() * vertical_s + self.cruise_kw(cruise_m_s) * forward_s) / 3600.0


@dataclass(frozen=True)
class Configuration:
    name: str
    number: int
    example: str
    winged: bool
    cruise_m_s: float
    climb_m_s: float
    descent_m_s: float
    accel_m_s2: float
    decel_m_s2: float
    heading_rate_rad_s: float | None  # multicopter: a heading-rate limit
    max_bank_rad: float | None  # winged: bank-limited turns
    head_on_tactic: Literal["descend_and_hover", "turn_right"]
    envelope: Envelope
    mav_type: int  # what the simulated autopilot announces in HEARTBEAT
    power: Power | None = None  # the energy proxy's airframe (campaign); None: no energy figure

    def turn_rate_rad_s(self, speed_m_s: float) -> float:
        """Heading rate available at a speed: fixed (multicopter) or g tan(bank) / V (winged)."""
        if self.max_bank_rad is None:
            assert self.heading_rate_rad_s is not None
            return self.heading_rate_rad_s
        limit = self.heading_rate_rad_s if self.heading_rate_rad_s is not None else math.radians(30.0)
        return min(limit, G_M_S2 * math.tan(self.max_bank_rad) / max(speed_m_s, 1.0))


@dataclass(frozen=True)
class Configurations:
    by_name: dict[str, Configuration]
    vertical_envelope: Envelope
    hover_speed_m_s: float

    def __getitem__(self, name: str) -> Configuration:
        return self.by_name[name]


def _envelope(t: Table) -> Envelope:
    shape = t.str("shape", choices=("concentric", "intersecting"))
    shift = t.float("forward_shift", min=0.0, max=1.0, exclusive_min=True) if shape == "intersecting" else 0.0
    env = Envelope(
        shape=shape,  # type: ignore[arg-type]  # checked by choices
        caution_m=t.float("caution_m", min=0.0, exclusive_min=True),
        warning_m=t.float("warning_m", min=0.0, exclusive_min=True),
        collision_m=t.float("collision_m", min=0.0, exclusive_min=True),
        caution_half_height_m=t.float("caution_half_height_m", min=0.0, exclusive_min=True),
        warning_half_height_m=t.float("warning_half_height_m", min=0.0, exclusive_min=True),
        collision_half_height_m=t.float("collision_half_height_m", min=0.0, exclusive_min=True),
        forward_shift=shift,
    )
    if not env.caution_m > env.warning_m > env.collision_m:
        raise t.error(
            "caution_m",
            "radii not nested: need caution_m > warning_m > collision_m, got "
            f"{env.caution_m} / {env.warning_m} / {env.collision_m}",
        )
    if not env.caution_half_height_m >= env.warning_half_height_m >= env.collision_half_height_m:
        raise t.error("caution_half_height_m", "half-heights not nested: need caution >= warning >= collision")
    t.done()
    return env


def _power(t: Table) -> Power:
    p = Power(
        mass_kg=t.float("mass_kg", min=0.0, exclusive_min=True),
        disk_area_m2=t.float("disk_area_m2", min=0.0, exclusive_min=True),
        figure_of_merit=t.float("figure_of_merit", min=0.0, max=1.0, exclusive_min=True),
        lift_to_drag=t.float("lift_to_drag", min=0.0, exclusive_min=True),
        propulsive_efficiency=t.float("propulsive_efficiency", min=0.0, max=1.0, exclusive_min=True),
    )
    t.done()
    return p


def load_configurations(path: Path) -> Configurations:
    root = Table(load_toml(path), str(path))
    by_name: dict[str, Configuration] = {}
    for name, t in root.tables("configurations"):
        if name not in CONFIGURATION_NAMES:
            raise t.error("", f"unknown configuration {name!r} (one of {', '.join(CONFIGURATION_NAMES)})")
        winged = t.has("max_bank_deg")
        heading_rate = (
            t.float("heading_rate_deg_s", min=0.0, exclusive_min=True)
            if (t.has("heading_rate_deg_s") or not winged)
            else None
        )
        bank = t.float("max_bank_deg", min=0.0, max=60.0, exclusive_min=True) if winged else None
        if t.bool("winged") != winged:
            raise t.error(
                "winged", "a winged configuration turns by max_bank_deg, a wingless one by heading_rate_deg_s"
            )
        by_name[name] = Configuration(
            name=name,
            number=t.int("number", min=1),
            example=t.str("example", default=""),
            winged=winged,
            cruise_m_s=t.float("cruise_m_s", min=0.0, max=150.0, exclusive_min=True),
            climb_m_s=t.float("climb_m_s", min=0.0, max=20.0, exclusive_min=True),
            descent_m_s=t.float("descent_m_s", min=0.0, max=20.0, exclusive_min=True),
            accel_m_s2=t.float("accel_m_s2", min=0.0, max=20.0, exclusive_min=True),
            decel_m_s2=t.float("decel_m_s2", min=0.0, max=20.0, exclusive_min=True),
            heading_rate_rad_s=None if heading_rate is None else math.radians(heading_rate),
            max_bank_rad=None if bank is None else math.radians(bank),
            head_on_tactic=t.str("head_on_tactic", choices=("descend_and_hover", "turn_right")),  # type: ignore[arg-type]
            envelope=_envelope(t.table("envelope")),
            mav_type=t.int("mav_type", min=0),
            power=_power(t.table("power")) if t.has("power") else None,
        )
        t.done()
    missing = [n for n in CONFIGURATION_NAMES if n not in by_name]
    if missing:
        raise root.error("configurations", f"missing configuration(s): {', '.join(missing)}")
    v = root.table("vertical_flight")
    envelope_of = v.str("envelope_of", choices=tuple(by_name))
    hover_speed = v.float("hover_speed_m_s", min=0.0, exclusive_min=True)
    v.done()
    root.done()
    return Configurations(by_name, by_name[envelope_of].envelope, hover_speed)
