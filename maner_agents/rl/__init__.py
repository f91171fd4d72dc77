"""Reinforcement learning with stable-baselines3: two Gymnasium views.

Fine-tuning MANER: ``gymnasium.make("maner_agents/RearrangeManer-v0", ...)``
(:mod:`maner_agents.rl.decision_env`, registered on ``import maner_agents``): per robot, one of
Algorithm 1's candidates (candidate 0 = Algorithm 1's own choice, so the all-zeros policy *is*
``maner``), per-candidate features, action masks; :mod:`maner_agents.rl.decision_policy`'s
``DecisionPolicy`` (PPO) and ``MaskableDecisionPolicy`` (MaskablePPO) start at MANER.

From scratch: ``gymnasium.make("maner_env/RearrangeCentral-v0", ...)``
(:mod:`maner_env.central`), the patch-level view: one agent controlling every robot with a
``MultiDiscrete`` (pick patch, place patch) action per robot and sb3-contrib action masks. It
works with ``make_vec_env`` / ``SubprocVecEnv``, ``PPO`` (``"MultiInputPolicy"``) and
``MaskablePPO``; an ``obs_size=96`` observation is 55.3 kB (uint8), so a 2048-step x 8-env
rollout buffer holds 0.91 GB of observations (+ 0.15 GB of masks for 2 robots, float32; 0.30 GB
for 4), under 2 GB.

Modules
-------
:mod:`maner_agents.rl.decision_env`
    :class:`~maner_agents.rl.decision_env.RearrangeManerEnv`, the decision-level view.
:mod:`maner_agents.rl.decision_policy`
    SB3 policies over its candidates that start at MANER; :func:`build_decision_model`.
:mod:`maner_agents.rl.decision_adapter`
    Benchmark adapter of decision-view models (``SB3Policy`` hands them to it).
:mod:`maner_agents.rl.train`
    Vectorised envs of both views, model builders, callbacks.
:mod:`maner_agents.rl.sb3_policy`
    :class:`~maner_agents.rl.sb3_policy.SB3Policy`, the benchmark adapter behind
    ``maner bench --policies sb3:PATH.zip``.
:mod:`maner_agents.rl.maner_sb3`
    :class:`~maner_agents.rl.maner_sb3.ManerActorCriticPolicy`: MaskablePPO policy whose
    pick/place logits are MANER's heatmap networks (initialised from the pretrained weights).
:mod:`maner_agents.rl.maner_features`
    MANER network inputs built from the central observation.
:mod:`maner_agents.rl.model_zip`
    :func:`~maner_agents.rl.model_zip.read_model_meta`: plain-JSON facts of an SB3 zip.

PettingZoo parameter sharing (SuperSuit) -- unsupported
-------------------------------------------------------
``supersuit.pettingzoo_env_to_vec_env_v1(maner_env.parallel_env(...))`` constructs (our
per-robot observation and action spaces are identical objects) and ``reset`` works, but the
route cannot train with SB3, for two reasons checked in ``tests/test_rl.py``:

1. the per-robot action space is a ``Dict`` (``mode``, ``pick``, ``place``); SB3's algorithms
   accept only ``Box``, ``Discrete``, ``MultiDiscrete`` and ``MultiBinary`` action spaces, so
   ``PPO("MultiInputPolicy", venv)`` raises an ``AssertionError`` on the action space;
2. ``concat_vec_envs_v1(..., base_class="stable_baselines3")`` steps a ``Dict`` action space with
   ``gymnasium.vector.utils.iterate`` over a batched dict, but SB3 hands it a list/array of
   per-env dicts, so ``step`` fails inside ``_iterate_dict`` (``TypeError`` for a list,
   ``IndexError`` for an object array: it indexes the batch by the Dict's keys).

Beyond the glue, per-robot parameter sharing would also break the joint semantics: MANER's
policy is centralised (σ plans all robots jointly, the pick of one robot constrains the others),
and each robot's observation holds only its own pose. Use the centralized env instead.
"""

from __future__ import annotations

__all__ = ["SB3Policy"]


def __getattr__(name: str):  # lazy: importing maner_agents.rl must not import SB3
    if name == "SB3Policy":
        from .sb3_policy import SB3Policy

        return SB3Policy
    raise AttributeError(name)
