"""Physical defaults of the robots and objects, in one place.

The numbers describe a TurtleBot3-class differential-drive robot (paper IV-A uses TurtleBot3
Burger/Waffle robots): the paper fixes the robot size at 0.4 m and the object size at 0.1 m;
the rest are the manufacturer's figures rounded to what a careful operator would run.

Every part of the package (scene generation, planner calls, physics, labels, baselines) reads
these values from a :class:`RobotSpec`; nothing hard-codes them.
"""

from __future__ import annotations

from dataclasses import dataclass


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
    """

    radius: float = 0.2
    max_speed: float = 0.22
    pick_duration: float = 2.0
    place_duration: float = 2.0
    reach: float = 0.4
    object_radius: float = 0.05

    def __post_init__(self) -> None:
        for name in ("radius", "max_speed", "reach", "object_radius"):
            value = getattr(self, name)
            if not (value > 0):
                raise ValueError(f"RobotSpec.{name} must be > 0, got {value!r}")
        for name in ("pick_duration", "place_duration"):
            value = getattr(self, name)
            if not (value >= 0):
                raise ValueError(f"RobotSpec.{name} must be >= 0, got {value!r}")
        if self.reach <= self.radius + self.object_radius:
            raise ValueError(
                f"RobotSpec.reach ({self.reach}) must exceed radius + object_radius "
                f"({self.radius + self.object_radius}) or no object could ever be reached"
            )


DEFAULT_ROBOT = RobotSpec()
