"""Deprecated alias of :mod:`maner_env.rules` (the env's rule book), kept for one release.

``from maner_env.tasking import X`` still works for every public name of :mod:`maner_env.rules`;
new code imports from :mod:`maner_env.rules`.
"""

from __future__ import annotations

from maner_env.rules import *  # noqa: F403
from maner_env.rules import __all__  # noqa: F401
