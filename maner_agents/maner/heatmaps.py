"""The heatmap sources of Algorithm 1: Φ_pick, Φ_feas and Φ_qual, or their teachers.

:class:`NetworkHeatmaps` evaluates the networks (lines 9 and 15-16 of Algorithm 1) on the encoded
perception, batched per network; :class:`LabelHeatmaps` (the oracle variant) computes the label
functions of :mod:`maner_agents.maner.labels` on the privileged ground-truth scene instead;
:class:`MixedHeatmaps` takes Φ_pick from one and Φ_feas / Φ_qual from the other (the
``oracle-pick`` / ``oracle-place`` diagnostic variants). All offer ``pick(ctx, robots=None) ->
(m, H_l, W_l)``, ``feas(ctx, picked, which=None)``, ``qual(ctx, picked, which=None)`` (each
``(len(which), H_l, W_l)``) and ``place(ctx, picked) -> (Q_feas, Q_qual)`` of every picked
object. ``robots`` / ``which`` name the rows to evaluate (default all): the policy asks only
for the heatmaps that can change its decision (:attr:`~.policy_config.ManerPolicyConfig.
full_heatmaps`); rows of ``pick`` not asked for are NaN.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .decision import Context

__all__ = ["LabelHeatmaps", "MixedHeatmaps", "NetworkHeatmaps"]


def _rows(which: Sequence[int] | None, n: int) -> list[int]:
    """The row indices ``which`` (default ``range(n)``), checked against ``n``."""
    rows = list(range(n)) if which is None else [int(i) for i in which]
    bad = [i for i in rows if not 0 <= i < n]
    if bad:
        raise ValueError(f"rows {bad} out of range for {n} entries")
    return rows


def _scatter(values: np.ndarray, rows: list[int], n: int) -> np.ndarray:
    """``(n, H_l, W_l)`` float array: ``values`` (``(len(rows), H_l, W_l)``) at ``rows``, NaN
    elsewhere."""
    out = np.full((n, *values.shape[1:]), np.nan, dtype=np.float32)
    if rows:
        out[rows] = values
    return out


def _stacked(maps: list[np.ndarray], ctx: Context) -> np.ndarray:
    """``maps`` stacked, or ``(0, H_l, W_l)`` when there is none."""
    if maps:
        return np.stack(maps)
    g = ctx.geometry.grid_size
    return np.zeros((0, g, g), dtype=np.float32)


class NetworkHeatmaps:
    """Φ_pick, Φ_feas, Φ_qual evaluated on encoded perception (batched per network).

    The image channels Φ_pick and Φ_qual share (:func:`~.encoding.net_images`) are encoded once
    per decision for every robot and both networks; the downsampled ``Z_T`` is kept while the
    target image stays the same (it is fixed for an episode).
    """

    def __init__(self, nets: Mapping[str, Any]) -> None:
        self.nets = dict(nets)
        configs = {name: net.config for name, net in self.nets.items()}
        first = next(iter(configs.values()))
        for name, cfg in configs.items():
            if (cfg.image_size, cfg.patch_size) != (first.image_size, first.patch_size):
                raise ValueError(
                    f"the networks must share image_size and patch_size; {name!r} has "
                    f"({cfg.image_size}, {cfg.patch_size}), expected "
                    f"({first.image_size}, {first.patch_size})"
                )
        self.net_config = first
        self._target_raw: np.ndarray | None = None
        self._target_down: np.ndarray | None = None
        self._images_ctx: Context | None = None  # held, so a new Context is never mistaken
        self._images: np.ndarray | None = None

    def images(self, ctx: Context) -> np.ndarray:
        """``(6, H, W)`` uint8 image channels of ``ctx`` (cached for the decision and, for
        ``Z_T``, while the target image is unchanged)."""
        from .encoding import downsample_image, net_images

        if self._images is not None and self._images_ctx is ctx:
            return self._images
        target = np.asarray(ctx.target)
        h = ctx.geometry.net_size
        if (self._target_down is None or self._target_down.shape[-1] != h
                or self._target_raw is None or not np.array_equal(self._target_raw, target)):
            self._target_raw = target.copy()
            self._target_down = downsample_image(target, h)
        self._images = net_images(ctx.current, None, ctx.geometry, self._target_down)
        self._images_ctx = ctx
        return self._images

    def _run(self, name: str, imgs: np.ndarray | None, maps: np.ndarray) -> np.ndarray:
        import torch

        with torch.inference_mode():
            return self.nets[name].predict(imgs, maps, batch_size=max(1, len(maps)))

    def pick(self, ctx: Context, robots: Sequence[int] | None = None) -> np.ndarray:
        """``(m, H_l, W_l)`` Q_pick of the robots ``robots`` (default all; other rows NaN)."""
        from .encoding import pick_input

        pos = ctx.robot_positions
        m = len(pos)
        rows = _rows(robots, m)
        if not rows:
            return _scatter(_stacked([], ctx), rows, m)
        images = self.images(ctx)
        inputs = [pick_input(ctx.current, ctx.target, pos[r], np.delete(pos, r, axis=0),
                             ctx.geometry, ctx.spec, images=images) for r in rows]
        out = self._run("pick", np.stack([x.img for x in inputs]),
                        np.stack([x.map for x in inputs]))
        return out if len(rows) == m else _scatter(out, rows, m)

    def feas(self, ctx: Context, picked: Sequence[int],
             which: Sequence[int] | None = None) -> np.ndarray:
        """``(len(which), H_l, W_l)`` Q_feas of the entries ``which`` of ``picked`` (default
        all); the other picked objects are the obstacles of each input."""
        from .encoding import feas_input

        est = ctx.estimate
        pos = np.asarray(est.object_positions, dtype=np.float64).reshape(-1, 2)
        maps = []
        for a in _rows(which, len(picked)):
            others = [q for b, q in enumerate(picked) if b != a]
            maps.append(feas_input(est.blocked, pos[picked[a]], pos[others], ctx.geometry,
                                   ctx.spec).map)
        return self._run("feas", None, np.stack(maps)) if maps else _stacked([], ctx)

    def qual(self, ctx: Context, picked: Sequence[int],
             which: Sequence[int] | None = None) -> np.ndarray:
        """``(len(which), H_l, W_l)`` Q_qual of the entries ``which`` of ``picked``."""
        from .encoding import qual_input

        est = ctx.estimate
        images = self.images(ctx)
        inputs = [qual_input(ctx.current, ctx.target, est.object_mask(int(picked[a])),
                             int(est.object_colors[picked[a]]), ctx.geometry, images=images)
                  for a in _rows(which, len(picked))]
        if not inputs:
            return _stacked([], ctx)
        return self._run("qual", np.stack([x.img for x in inputs]),
                         np.stack([x.map for x in inputs]))

    def place(self, ctx: Context, picked: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """``(Q_feas, Q_qual)`` of every picked object, each ``(len(picked), H_l, W_l)``."""
        return self.feas(ctx, picked), self.qual(ctx, picked)


class LabelHeatmaps:
    """The networks' teachers: label functions on the privileged ground-truth scene."""

    def __init__(self, label_config: Any = None) -> None:
        from .labels import DEFAULT_LABELS

        self.label_config = DEFAULT_LABELS if label_config is None else label_config
        self.scene: Any = None

    def _truth(self) -> Any:
        if self.scene is None:
            raise RuntimeError("the oracle variants need set_scene(scene) before act()")
        return self.scene

    def _scene_index(self, ctx: Context, objects: Sequence[int]) -> list[int]:
        """Ground-truth index of perceived objects (nearest true object of the same colour)."""
        truth = self._truth()
        out = []
        for o in objects:
            p = ctx.estimate.object_positions[o]
            d = np.linalg.norm(truth.object_positions - p, axis=1)
            same = truth.object_colors == ctx.estimate.object_colors[o]
            d = np.where(same, d, d + 1e3)
            out.append(int(np.argmin(d)))
        return out

    def pick(self, ctx: Context, robots: Sequence[int] | None = None) -> np.ndarray:
        """``(m, H_l, W_l)`` pick labels of the robots ``robots`` (default all; others NaN)."""
        from .labels import pick_label, planning_grid

        truth = self._truth()
        m = truth.n_robots
        rows = _rows(robots, m)
        grid = planning_grid(truth) if rows else None
        out = _stacked([pick_label(truth, r, ctx.geometry, self.label_config, grid)
                        for r in rows], ctx)
        return out if len(rows) == m else _scatter(out, rows, m)

    def feas(self, ctx: Context, picked: Sequence[int],
             which: Sequence[int] | None = None) -> np.ndarray:
        """``(len(which), H_l, W_l)`` feasibility labels of the entries ``which`` of ``picked``."""
        from .labels import feas_label

        idx = self._scene_index(ctx, picked)
        out = [feas_label(self.scene, idx[a], [q for b, q in enumerate(idx)
                                               if b != a and q != idx[a]],
                          ctx.geometry, self.label_config)
               for a in _rows(which, len(picked))]
        return _stacked(out, ctx)

    def qual(self, ctx: Context, picked: Sequence[int],
             which: Sequence[int] | None = None) -> np.ndarray:
        """``(len(which), H_l, W_l)`` quality labels of the entries ``which`` of ``picked``."""
        from .labels import qual_label

        idx = self._scene_index(ctx, [picked[a] for a in _rows(which, len(picked))])
        return _stacked([qual_label(self.scene, o, ctx.geometry, self.label_config)
                         for o in idx], ctx)

    def place(self, ctx: Context, picked: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """``(Q_feas, Q_qual)`` labels of every picked object."""
        return self.feas(ctx, picked), self.qual(ctx, picked)


class MixedHeatmaps:
    """One source for Φ_pick and another for Φ_feas / Φ_qual (the ``oracle-pick`` and
    ``oracle-place`` variants: the label functions stand in for one stage of Algorithm 1, the
    networks do the other), to tell which stage's networks cost the policy most.

    Parameters
    ----------
    pick_source, place_source : NetworkHeatmaps or LabelHeatmaps
        What :meth:`pick` and :meth:`place` ask.
    """

    def __init__(self, pick_source: Any, place_source: Any) -> None:
        self.pick_source = pick_source
        self.place_source = place_source

    @property
    def labels(self) -> LabelHeatmaps:
        """The label-function source (the one that reads the privileged scene)."""
        return next(s for s in (self.pick_source, self.place_source)
                    if isinstance(s, LabelHeatmaps))

    def pick(self, ctx: Context, robots: Sequence[int] | None = None) -> np.ndarray:
        return self.pick_source.pick(ctx, robots)

    def feas(self, ctx: Context, picked: Sequence[int],
             which: Sequence[int] | None = None) -> np.ndarray:
        return self.place_source.feas(ctx, picked, which)

    def qual(self, ctx: Context, picked: Sequence[int],
             which: Sequence[int] | None = None) -> np.ndarray:
        return self.place_source.qual(ctx, picked, which)

    def place(self, ctx: Context, picked: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        return self.place_source.place(ctx, picked)
