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

#: Robot body fill: achromatic dark grey, darker than every floor grey and lighter than the
#: obstacles, so that perception's chroma channel sees only the objects and the ID rings.
ROBOT_BODY_RGB: tuple[int, int, int] = (80, 80, 80)

#: Identification ring colour of robot ``i`` (up to 6 robots). Hue angles (opponent-colour
#: ``atan2(sqrt(3)/2 (G - B), R - (G + B)/2)``) of the first four are 45, 87, 182 and 300
#: degrees: >= 41 degrees from each other and from the object classes (red 0, green 128,
#: blue 230). No channel is saturated at 255, so a lighting gain up to ~1.1 shifts no hue and
#: stronger gains shift hues by well under half the spacing.
ROBOT_ID_RGB: tuple[tuple[int, int, int], ...] = (
    (230, 170, 0),  # amber
    (220, 0, 220),  # magenta
    (0, 200, 210),  # cyan
    (120, 220, 0),  # lime
    (150, 0, 230),  # violet
    (240, 120, 170),  # pink
)

#: Floor grey range (inclusive), paper IV-A.
FLOOR_GRAY_RANGE: tuple[int, int] = (128, 255)

#: Standard deviation of the per-object Gaussian colour noise, per channel.
OBJECT_COLOR_NOISE_STD: float = 12.0
