"""AEC (agent-environment-cycle) form of the rearrangement env.

:func:`aec_env` wraps :class:`~maner_env.parallel.RearrangeParallelEnv` with PettingZoo's
``parallel_to_aec`` machinery: agents act in index order and the macro-step runs once the last
live agent has acted (all robots still execute synchronously). Each agent's action is validated
as soon as that agent steps, so a malformed action raises ``ValueError`` without being stored
and the env stays usable; the standard ``OrderEnforcingWrapper`` is applied on top.
"""

from __future__ import annotations

from typing import Any

from pettingzoo import AECEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from maner_env.actions import parse_action
from maner_env.parallel import RearrangeParallelEnv


class RearrangeAECEnv(parallel_to_aec_wrapper):
    """``parallel_to_aec`` with per-agent action validation (see the module docstring)."""

    def step(self, action: Any) -> None:
        """Store the selected agent's action (validated); run the macro-step after the last."""
        agent = self.agent_selection
        if not (self.terminations[agent] or self.truncations[agent]):
            parse_action(agent, action, self.env.unwrapped.config.image_size)
        super().step(action)


def aec_env(**kwargs: Any) -> AECEnv:
    """Create the AEC env: ``OrderEnforcingWrapper(RearrangeAECEnv(RearrangeParallelEnv(...)))``.

    Parameters
    ----------
    **kwargs
        :class:`~maner_env.config.EnvConfig` keywords (or ``config=EnvConfig(...)``).
    """
    return OrderEnforcingWrapper(RearrangeAECEnv(RearrangeParallelEnv(**kwargs)))
