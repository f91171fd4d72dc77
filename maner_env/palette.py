"""Colours the renderer draws with and perception reads back.

The renderer (:mod:`maner_env.render`) and the classical perception (:mod:`maner_agents.perception`)
share these constants so that the image format is defined in one place. All colours are RGB
uint8 triples (images are RGB, not OpenCV's BGR).

* Floor: uniform grey, randomised per episode in ``[128, 255]`` (paper IV-A).
* Static obstacles: near-black :data:`OBSTACLE_RGB`.
* Objects: discs of :data:`OBJECT_CLASS_RGB` (red, green, blue) plus per-object Gaussian noise.
* Robots: discs filled with :data:`ROBOT_BODY_RGB` and an identification ring whose colour
  :data:`ROBOT_ID_RGB` ``[i]`` names robot ``i``, with a short heading tick.
"""

from __future__ import annotations

#: Object colour classes, index = class id used in ``Scene.object_colors``.
COLOR_NAMES: tuple[str, ...] = ("red", "green", "blue")

#: Nominal RGB of each object colour class (before per-object noise).
OBJECT_CLASS_RGB: tuple[tuple[int, int, int], ...] = ((210, 40, 40), (40, 180, 60), (40, 70, 210))

#: Static obstacles.
OBSTACLE_RGB: tuple[int, int, int] = (25, 25, 25)

#: Robot body fill (dark slate, distinct from obstacles and from every floor grey).
ROBOT_BODY_RGB: tuple[int, int, int] = (70, 70, 90)

#: Identification ring colour of robot ``i`` (up to 6 robots): hues far from red/green/blue.
ROBOT_ID_RGB: tuple[tuple[int, int, int], ...] = (
    (255, 220, 0),  # yellow
    (255, 0, 255),  # magenta
    (0, 230, 230),  # cyan
    (255, 140, 0),  # orange
    (160, 0, 255),  # violet
    (255, 110, 180),  # pink
)

#: Floor grey range (inclusive), paper IV-A.
FLOOR_GRAY_RANGE: tuple[int, int] = (128, 255)

#: Standard deviation of the per-object Gaussian colour noise, per channel.
OBJECT_COLOR_NOISE_STD: float = 12.0
