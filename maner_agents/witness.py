"""The ``witness`` policy: replays a certified scene's witness (PRIVILEGED upper reference).

A certified scene (env keyword ``certified=True``, :mod:`maner_env.certify`) carries on its
ground truth a :class:`~maner_env.certify.Witness`: the macro-actions that solved it in a copy
of the env at generation. This policy declares ``requires_privileged_scene = True``, takes the
witness from the scene it is handed at the start of the episode and returns its actions step by
step (every robot waits once the witness is exhausted). In the env that generated the scene
(same config, same reset seed) the replay is exact, so the witness solves 100 % of certified
episodes; its DT is an upper reference for what is achievable on each scene.
"""

from __future__ import annotations

from typing import Any

from maner_agents.policy import BasePolicy

__all__ = ["WitnessPolicy"]


class WitnessPolicy(BasePolicy):
    """Replay ``scene.witness`` (see the module docstring)."""

    name = "witness"
    requires_privileged_scene = True

    def __init__(self) -> None:
        super().__init__()
        self._witness: Any = None
        self._step = 0

    def reset(self, infos: dict[str, dict[str, Any]], seed: int | None = None) -> None:
        """Start an episode (the witness comes with the first :meth:`set_scene`)."""
        super().reset(infos, seed)
        self._witness = None
        self._step = 0

    def set_scene(self, scene: Any) -> None:
        """Take the witness from the episode's first ground-truth scene.

        Raises
        ------
        ValueError
            The scene has no witness (the env was not built with ``certified=True``).
        """
        if self._witness is not None:
            return
        witness = getattr(scene, "witness", None)
        if witness is None:
            raise ValueError("the witness policy needs certified scenes: build the env with "
                             "certified=True (e.g. maner bench --env certified=True)")
        self._witness = witness

    def act(self, observations: dict[str, Any]) -> dict[str, Any]:
        """The witness's joint action of the current step (wait after its last step)."""
        from maner_env.actions import wait_action

        if self._witness is None:
            raise RuntimeError("WitnessPolicy.act called before set_scene (it is privileged)")
        agents = list(observations)
        if self._step >= len(self._witness):
            return {a: wait_action() for a in agents}
        names = [f"robot_{i}" for i in range(self._witness.n_agents)]
        full = self._witness.actions(self._step, names)
        self._step += 1
        return {a: full[a] if a in full else wait_action() for a in agents}
