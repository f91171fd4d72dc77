"""Physical defaults of the robots and objects, in one place.

The numbers describe a TurtleBot3-class differential-drive robot (paper IV-A uses TurtleBot3
Burger/Waffle robots): the paper fixes the robot size at 0.4 m and the object size at 0.1 m;
the rest are the manufacturer's figures rounded to what a careful operator would run.

Every part of the package (scene generation, planner calls, physics, labels, baselines) reads
these values from a :class:`RobotSpec`; nothing hard-codes them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Real

#: Allowed ``(lo, hi)`` range of each :class:`RobotSpec` field (inclusive; ``reach`` must also
#: exceed ``radius + object_radius``). Generous around a TurtleBot3, but finite: a speed of
#: 1e-9 m/s or a dwell of 1e6 s turns one macro-step into hours of simulated time and gigabytes
#: of planner state.
ROBOT_RANGES: dict[str, tuple[float, float]] = {
    "radius": (0.05, 1.0),
    "max_speed": (0.05, 2.0),
    "pick_duration": (0.0, 60.0),
    "place_duration": (0.0, 60.0),
    "reach": (0.05, 2.0),
    "object_radius": (0.01, 0.5),
}


@dataclass(frozen=True)
class RobotSpec:
    """Kinematic and manipulation constants of one robot type.

    Attributes
    ----------
    radius : float
        Disc radius in metres (paper: robots are 0.4 m across).
    max_speed : float
        Cruise speed in m/s used by the planner and the low-level controller
        (TurtleBot3 Waffle: 0.26 m/s maximum; we plan at 0.22 m/s).
    pick_duration : float
        Seconds a robot spends still at the object while picking it.
    place_duration : float
        Seconds a robot spends still at the place point while putting the object down.
    reach : float
        Largest distance in metres between the robot's centre and an object's centre at which
        the robot can pick or place it. Goals for the planner are therefore regions (an annulus
        of free cells within ``reach`` of the point), never the point itself.
    object_radius : float
        Radius of the movable objects in metres (paper: objects are 0.1 m across).

    Every field must be a finite number within :data:`ROBOT_RANGES` (else ``ValueError``
    naming the field and its range).
    """

    radius: float = 0.2
    max_speed: float = 0.22
    pick_duration: float = 2.0
    place_duration: float = 2.0
    reach: float = 0.4
    object_radius: float = 0.05

    def __post_init__(self) -> None:
        for name, (lo, hi) in ROBOT_RANGES.items():
            value = getattr(self, name)
            if (not isinstance(value, Real) or isinstance(value, bool)
                    or not math.isfinite(float(value)) or not (lo <= float(value) <= hi)):
                unit = "s" if name.endswith("duration") else "m/s" if name == "max_speed" else "m"
                raise ValueError(
                    f"RobotSpec.{name} must be a finite number in [{lo:g}, {hi:g}] {unit}, "
                    f"got {value!r}"
                )
        if self.reach <= self.radius + self.object_radius:
            raise ValueError(
                f"RobotSpec.reach ({self.reach}) must exceed radius + object_radius "
                f"({self.radius + self.object_radius}) or no object could ever be reached"
            )


DEFAULT_ROBOT = RobotSpec()
