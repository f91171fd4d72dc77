"""maner_env: multi-robot object rearrangement environments (PettingZoo and Gymnasium).

Entry points
------------
``maner_env.parallel_env(**config)``
    Native PettingZoo ``ParallelEnv`` (:class:`maner_env.parallel.RearrangeParallelEnv`; its
    module docstring specifies spaces, macro-action semantics, rewards and episode metrics).
``maner_env.env(**config)``
    The AEC form (:mod:`maner_env.aec`).
``maner_env.central_env(**config)``
    Single-agent Gymnasium view over the joint action (:mod:`maner_env.central`, for SB3).

``config`` are the :class:`maner_env.config.EnvConfig` keywords (``n_agents``, ``n_objects``,
``n_obstacles``, ``arena_size``, ``task``, ``image_size``, ``max_cycles``, ``render_mode``, the
noise knobs, ``planner_budget``, ...).

Importing the package registers ``"maner_env/Rearrange-v0"`` in PettingZoo's registries
(``pettingzoo.make("parallel" | "aec", "maner_env/Rearrange-v0", **config)``, when the installed
PettingZoo has a registry) and ``"maner_env/RearrangeCentral-v0"`` with
``gymnasium.register`` (``gymnasium.make("maner_env/RearrangeCentral-v0", **config)``). The
env modules themselves (pymunk, OpenCV, scipy) are imported only when an env is created.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pettingzoo import AECEnv

    from maner_env.central import RearrangeCentralEnv
    from maner_env.parallel import RearrangeParallelEnv

__all__ = ["CENTRAL_ENV_ID", "ENV_ID", "central_env", "env", "parallel_env"]

ENV_ID = "maner_env/Rearrange-v0"
"""PettingZoo registry id (both ``"parallel"`` and ``"aec"``)."""
CENTRAL_ENV_ID = "maner_env/RearrangeCentral-v0"
"""Gymnasium registry id of the centralized single-agent view."""


def parallel_env(**kwargs: Any) -> RearrangeParallelEnv:
    """Create the PettingZoo parallel env (see :mod:`maner_env.parallel`)."""
    from maner_env.parallel import RearrangeParallelEnv

    return RearrangeParallelEnv(**kwargs)


def env(**kwargs: Any) -> AECEnv:
    """Create the PettingZoo AEC env (see :mod:`maner_env.aec`)."""
    from maner_env.aec import aec_env

    return aec_env(**kwargs)


def central_env(**kwargs: Any) -> RearrangeCentralEnv:
    """Create the centralized Gymnasium env (see :mod:`maner_env.central`)."""
    from maner_env.central import RearrangeCentralEnv

    return RearrangeCentralEnv(**kwargs)


def _register() -> None:
    try:
        from pettingzoo import register as pz_register
    except ImportError:  # PettingZoo < 1.27 has no registry
        pz_register = None
    if pz_register is not None:
        from pettingzoo import aec_registry, parallel_registry

        if ENV_ID not in parallel_registry:
            pz_register("parallel", ENV_ID, entry_point="maner_env:parallel_env")
        if ENV_ID not in aec_registry:
            pz_register("aec", ENV_ID, entry_point="maner_env:env")
    import gymnasium

    if CENTRAL_ENV_ID not in gymnasium.registry:
        from gymnasium.envs.registration import WrapperSpec

        # Outermost wrapper forwarding action_masks() (maner_env.central.ActionMasksForwarded).
        masks = WrapperSpec("ActionMasksForwarded", "maner_env.central:ActionMasksForwarded", {})
        gymnasium.register(CENTRAL_ENV_ID, entry_point="maner_env.central:RearrangeCentralEnv",
                           additional_wrappers=(masks,))


_register()
