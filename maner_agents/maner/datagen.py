"""Training data for Φ_pick, Φ_feas and Φ_qual (paper IV-B): scenes -> inputs + labels -> shards.

Recipe (:class:`DatagenConfig`; the paper uses 600 environments x 20 configurations):

1. **Environment** ``e``: a domain-randomized static arena from
   :func:`maner_env.generator.generate_scene` (arena 4.5-5.5 m, 5-14 obstacles of diverse
   shapes, floor grey 128-255), with ``n_agents`` drawn from :attr:`DatagenConfig.n_agents`.
2. **Configuration** ``k`` of the environment: objects, targets and robots redrawn on the same
   obstacles (the generator's own samplers and feasibility rules), ``n_objects`` drawn from
   :attr:`DatagenConfig.n_objects`, task shuffle / sort / random drawn 40 / 30 / 30.
3. **State**: with probability :attr:`~DatagenConfig.intermediate_prob` the configuration is
   turned into a *mid-episode* state: a random fraction (up to
   :attr:`~DatagenConfig.max_placed_fraction`) of the objects is moved onto same-coloured targets
   (where the spot is free), a few others to random free spots (intermediate placements), and
   the robots to random free poses; else the freshly generated start state is used.
4. **Images**: ``Z_t`` / ``Z_T`` rendered by :class:`~maner_env.render.SceneRenderer` at
   :attr:`~DatagenConfig.image_size` (the env's resolution), then area-downsampled to the net
   resolution by :mod:`.encoding` -- the same code the policy runs on perception output.
5. **Samples** (inputs from the ground truth via :func:`.encoding.scene_view`, labels from
   :mod:`.labels`): one Φ_pick sample per robot; then each robot picks an object (the label's
   best unclaimed object with probability :attr:`~DatagenConfig.argmax_pick_prob`, else a random
   reachable unclaimed one, misplaced objects first) and contributes one Φ_feas and one Φ_qual
   sample for it (the other robots' picks are the ``-1`` discs of ``M_f``).

Output: one :class:`~.dataset.ShardWriter` directory per network (``OUT/pick``, ``OUT/feas``,
``OUT/qual``). Shard ``s`` holds environments ``[s * envs_per_shard, (s + 1) * envs_per_shard)``,
drawn from ``np.random.default_rng(writer.shard_seed(s))`` -- so a shard is a deterministic
function of the config and its index, whichever process computes it. Shards are computed in
parallel (local processes or Ray) and written in order by the main process; re-running the same
command continues after the last complete shard of each network.

Every manifest records the recipe (``generator_config``), the label code (:func:`label_code`:
the label module's ``LABELS_VERSION`` if it has one and the sha256 of its source and of
:mod:`.label_config` -- resuming with other label code is refused) and, per shard, its seed,
environment range and state count (deterministic facts only: the same seed regenerates the same
manifests).
``OUT/datagen.json`` (:data:`SUMMARY_NAME`) sums it up: config, label code,
states and samples per network, each manifest's sha256 (:func:`dataset_fingerprint` hashes
them into one identifier of the whole dataset) and the measured rate of every call (states per
wall second and per worker CPU second).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import multiprocessing as mp
import os
import time
from collections.abc import Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from maner_env.camera import Camera
from maner_env.config import MIXED_TASK_PROBS, TASKS, EnvConfig
from maner_env.generator import OBJECT_GAP, ROBOT_CLEARANCE, generate_scene
from maner_env.render import SceneRenderer
from maner_env.scene import Scene

from .config import NET_NAMES, PRESET_NAMES
from .datagen_config import DatagenConfig, datagen_preset, parse_label_overrides
from .encoding import NetGeometry, feas_input, pick_input, qual_input, scene_view
from .labels import (
    feas_label,
    pick_label,
    pick_scores,
    planning_grid,
    qual_label,
)
from .shards import ShardWriter, _atomic_write_bytes, manifest_hash, read_manifest

__all__ = [
    "DATAGEN_VERSION",
    "DatagenConfig",
    "SUMMARY_NAME",
    "configure",
    "datagen_preset",
    "dataset_fingerprint",
    "label_code",
    "read_summary",
    "generate_dataset",
    "generate_shard",
    "main_datagen",
    "make_state",
    "state_samples",
]

#: Version of the recipe, stored in every manifest's ``generator_config``.
DATAGEN_VERSION = 1

#: Configuration redraws on one environment before a fresh environment is drawn instead.
MAX_CONFIG_ATTEMPTS = 20

#: File name of the dataset-level summary written beside the per-network directories.
SUMMARY_NAME = "datagen.json"


def label_code() -> dict[str, Any]:
    """Identity of the label code: ``{"module", "version", "source_sha256"}``.

    ``version`` is ``maner_agents.maner.labels.LABELS_VERSION`` when the module defines one
    (else ``None``); ``source_sha256`` hashes the sources of the module and of
    :mod:`.label_config`, so any edit of the label functions or their constants gives a new
    identity (conservative: a docstring edit does too).
    """
    from . import label_config, labels

    src = Path(labels.__file__).read_bytes() + Path(label_config.__file__).read_bytes()
    return {
        "module": labels.__name__,
        "version": getattr(labels, "LABELS_VERSION", None),
        "source_sha256": hashlib.sha256(src).hexdigest(),
    }


# ============================================================================ scenes
def _configuration(env_scene: Scene, n_objects: int, task: str,
                   rng: np.random.Generator) -> Scene | None:
    """Objects, targets and robots redrawn on ``env_scene``'s obstacles (None if it fails):
    one draw of :func:`maner_env.generator.generate_configuration`, so every rule of the
    generator (clearances, reachability, balanced noisy colours, task semantics) holds."""
    from maner_env.generator import generate_configuration

    try:
        return generate_configuration(env_scene, rng, n_objects=n_objects, task=task,
                                      attempts=1)
    except RuntimeError:
        return None


def _assignment(scene: Scene) -> np.ndarray:
    """Object -> same-coloured target assignment (min total distance), ``(N,)`` target index."""
    from scipy.optimize import linear_sum_assignment

    d = np.linalg.norm(scene.object_positions[:, None] - scene.target_positions[None], axis=-1)
    d = d + 1e6 * (scene.object_colors[:, None] != scene.target_colors[None, :])
    rows, cols = linear_sum_assignment(d)
    out = np.full(scene.n_objects, -1, dtype=np.int64)
    out[rows] = cols
    return out


def make_state(scene: Scene, config: DatagenConfig, rng: np.random.Generator) -> Scene:
    """A mid-episode state of configuration ``scene`` (see the module docstring, step 3).

    Objects are moved onto their assigned same-coloured targets in random order when the spot
    is clear (``2 * object_radius + OBJECT_GAP`` from every other object), some misplaced ones
    to random valid spots, then the robots are redrawn at random free poses clear of the
    objects. Returns a new scene; ``scene`` is unchanged.
    """
    from maner_env import generator as gen

    out = scene.copy()
    robot = out.robot
    n = out.n_objects
    sep = 2 * robot.object_radius + OBJECT_GAP
    frac = rng.uniform(0.0, config.max_placed_fraction)
    assign = _assignment(out)
    moved = np.zeros(n, dtype=bool)
    for i in rng.permutation(n)[: int(round(frac * n))]:
        t = out.target_positions[assign[i]]
        others = np.delete(out.object_positions, i, axis=0)
        if len(others) == 0 or np.min(np.linalg.norm(others - t, axis=1)) >= sep:
            out.object_positions[i] = t
            moved[i] = True
    grid = out.static_grid()
    sampler = gen.PlacementSampler(out.obstacles, grid, robot)
    ext = grid.width * grid.cell_size
    for i in np.flatnonzero(~moved):
        if rng.random() >= config.displaced_prob:
            continue
        others = np.delete(out.object_positions, i, axis=0)
        try:
            p = gen.sample_points(rng, 1, sampler.object_ok, ext, sep, others, sep, "object",
                                  batches=2)
        except gen.SamplingError:
            continue
        out.object_positions[i] = p[0]
    robot_obj = robot.radius + robot.object_radius + ROBOT_CLEARANCE
    try:
        xy = gen.sample_points(rng, out.n_robots, sampler.robot_ok, ext,
                               2 * robot.radius + ROBOT_CLEARANCE, out.object_positions,
                               robot_obj, "robots")
        heading = rng.uniform(-np.pi, np.pi, size=(out.n_robots, 1))
        out.robot_poses = np.hstack([xy, heading])
    except gen.SamplingError:
        pass  # keep the configuration's robots (they are clear of the original objects)
    return out


# ============================================================================ samples
Sample = tuple[np.ndarray | None, np.ndarray, np.ndarray]


def _choose_picks(scores: list[np.ndarray], placed: np.ndarray, config: DatagenConfig,
                  rng: np.random.Generator) -> list[int]:
    """One object per robot (``-1`` = none), distinct, in a random robot order."""
    m = len(scores)
    picks = [-1] * m
    taken: set[int] = set()
    for r in rng.permutation(m):
        s = scores[r]
        avail = np.array([i for i in range(len(s)) if i not in taken and s[i] > 0], dtype=int)
        if avail.size == 0:
            continue
        if rng.random() < config.argmax_pick_prob:
            j = int(avail[np.argmax(s[avail])])
        else:
            pool = avail[~placed[avail]]
            pool = pool if pool.size else avail
            j = int(rng.choice(pool))
        picks[r] = j
        taken.add(j)
    return picks


def state_samples(scene: Scene, config: DatagenConfig,
                  rng: np.random.Generator) -> dict[str, list[Sample]]:
    """Render one state and build its Φ_pick, Φ_feas and Φ_qual samples.

    Returns
    -------
    dict
        ``{"pick": [...], "feas": [...], "qual": [...]}``, each a list of ``(img, map, y)``
        in storage form (``img`` None for feas).
    """
    from maner_env.matching import match_targets

    camera = Camera.for_arena(scene.arena_size, config.image_size)
    geometry = NetGeometry(camera, config.net_size, config.patch_size)
    renderer = SceneRenderer(scene, camera)
    current, target = renderer.current(scene), renderer.target()
    view = scene_view(scene, camera)
    grid = planning_grid(scene)
    out: dict[str, list[Sample]] = {k: [] for k in NET_NAMES}
    pos = view.robot_positions
    scores = []
    for r in range(scene.n_robots):
        x = pick_input(current, target, pos[r], np.delete(pos, r, axis=0), geometry, scene.robot)
        y = pick_label(scene, r, geometry, config.labels, grid)
        out["pick"].append((x.img, x.map, y))
        scores.append(pick_scores(scene, r, config.labels, grid))
    placed = match_targets(scene, tolerance=config.labels.success_tol).object_target >= 0
    picks = _choose_picks(scores, placed, config, rng)
    chosen = [p for p in picks if p >= 0]
    for p in chosen:
        others = [q for q in chosen if q != p]
        f = feas_input(view.blocked, scene.object_positions[p], scene.object_positions[others],
                       geometry, scene.robot)
        out["feas"].append((None, f.map, feas_label(scene, p, others, geometry, config.labels)))
        q = qual_input(current, target, view.object_mask(p), int(scene.object_colors[p]),
                       geometry)
        out["qual"].append((q.img, q.map, qual_label(scene, p, geometry, config.labels)))
    return out


def _draw_task(config: DatagenConfig, rng: np.random.Generator) -> str:
    if config.task != "mixed":
        return config.task
    return TASKS[int(rng.choice(len(TASKS), p=MIXED_TASK_PROBS))]


def _environment_states(config: DatagenConfig, rng: np.random.Generator) -> Iterator[Scene]:
    """The ``configs_per_env`` states of one environment."""
    n_agents = int(rng.choice(config.n_agents))
    env_cfg = EnvConfig(n_agents=n_agents, n_objects=int(max(config.n_objects)),
                        task="random", image_size=config.image_size)
    env_scene = generate_scene(env_cfg, rng)
    done = 0
    failures = 0
    while done < config.configs_per_env:
        n_obj = int(rng.choice(config.n_objects))
        scene = _configuration(env_scene, n_obj, _draw_task(config, rng), rng)
        if scene is None:
            failures += 1
            if failures >= MAX_CONFIG_ATTEMPTS:  # this arena is too tight: draw another one
                env_scene = generate_scene(env_cfg, rng)
                failures = 0
            continue
        if rng.random() < config.intermediate_prob:
            scene = make_state(scene, config, rng)
        done += 1
        yield scene


def generate_shard(config: DatagenConfig, shard_index: int, seed: int) -> dict[str, list[Sample]]:
    """All samples of shard ``shard_index`` (its environments), drawn from ``seed``.

    Deterministic: the same ``(config, shard_index, seed)`` gives identical arrays.
    """
    if not (0 <= shard_index < config.n_shards):
        raise ValueError(f"shard_index must be in [0, {config.n_shards - 1}], got {shard_index}")
    rng = np.random.default_rng(seed)
    lo = shard_index * config.envs_per_shard
    hi = min(lo + config.envs_per_shard, config.n_envs)
    out: dict[str, list[Sample]] = {k: [] for k in NET_NAMES}
    for _ in range(lo, hi):
        for scene in _environment_states(config, rng):
            for k, v in state_samples(scene, config, rng).items():
                out[k].extend(v)
    return out


ShardResult = tuple[int, dict[str, list[Sample]], float]


def _shard_job(args: tuple[dict[str, Any], int, int]) -> ShardResult:
    """``(index, samples, cpu_seconds)`` of one shard (CPU time of the process computing it)."""
    cfg_dict, index, seed = args
    c0 = time.process_time()
    samples = generate_shard(DatagenConfig.from_dict(cfg_dict), index, seed)
    return index, samples, time.process_time() - c0


def _shard_envs(config: DatagenConfig, index: int) -> tuple[int, int]:
    lo = index * config.envs_per_shard
    return lo, min(lo + config.envs_per_shard, config.n_envs)


# ============================================================================ driver
def _writers(out_dir: Path, config: DatagenConfig) -> dict[str, ShardWriter]:
    gen_cfg = {**config.to_dict(), "datagen_version": DATAGEN_VERSION}
    code = label_code()
    return {
        net: ShardWriter(out_dir / net, net, image_size=config.net_size,
                         grid_size=config.grid_size, shard_size=config.shard_capacity,
                         generator_config=gen_cfg, base_seed=config.seed, label_code=code)
        for net in NET_NAMES
    }


def read_summary(out_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """``OUT/datagen.json`` as a dict (``{}`` when there is none yet).

    Raises
    ------
    ValueError
        If the file exists but is not a JSON object (naming it).
    """
    path = Path(out_dir) / SUMMARY_NAME
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"dataset summary {path} is not valid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"dataset summary {path} must hold a JSON object")
    return data


def dataset_fingerprint(out_dir: str | os.PathLike[str],
                        nets: tuple[str, ...] | list[str] = NET_NAMES) -> str:
    """One sha256 for a whole dataset: of the nets' manifest hashes (``net:sha256`` lines).

    A manifest lists every shard's sha256, so this identifies the exact bytes trained on.
    """
    lines = "".join(f"{net}:{manifest_hash(Path(out_dir) / net)}\n" for net in nets)
    return hashlib.sha256(lines.encode()).hexdigest()


def _write_summary(out: Path, config: DatagenConfig, writers: dict[str, ShardWriter],
                   runs: list[dict[str, Any]]) -> None:
    manifests = {net: read_manifest(w.directory) for net, w in writers.items()}
    n_shards = min(len(m["shards"]) for m in manifests.values())
    states = sum(int(sh.get("meta", {}).get("n_states", 0))
                 for sh in manifests["pick"]["shards"][:n_shards])
    summary = {
        "datagen_version": DATAGEN_VERSION,
        "config": config.to_dict(),
        "label_code": manifests["pick"]["label_code"],
        "shards_done": n_shards,
        "shards_total": config.n_shards,
        "states": states,
        "states_total": config.n_envs * config.configs_per_env,
        "samples": {net: sum(sh["n_samples"] for sh in m["shards"])
                    for net, m in manifests.items()},
        "manifest_sha256": {net: manifest_hash(w.directory) for net, w in writers.items()},
        "fingerprint": dataset_fingerprint(out),
        "runs": runs,
    }
    text = (json.dumps(summary, indent=1, sort_keys=True) + "\n").encode()
    _atomic_write_bytes(out / SUMMARY_NAME, lambda f: f.write(text))


def _local_results(jobs: list[tuple[dict[str, Any], int, int]], workers: int
                   ) -> Iterator[ShardResult]:
    """Yield job results in order, keeping at most ``2 * workers`` shards in flight."""
    if workers <= 1:
        for job in jobs:
            yield _shard_job(job)
        return
    # Workers run numpy/OpenCV/scipy only (no torch ops), so forking is safe and avoids
    # re-importing everything per worker; platforms without fork use spawn.
    methods = mp.get_all_start_methods()
    ctx = mp.get_context("fork" if "fork" in methods else "spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        pending: list[Future] = []
        it = iter(jobs)
        for job in it:
            pending.append(pool.submit(_shard_job, job))
            if len(pending) >= 2 * workers:
                break
        try:
            while pending:
                result = pending.pop(0).result()
                nxt = next(it, None)
                if nxt is not None:
                    pending.append(pool.submit(_shard_job, nxt))
                yield result
        finally:  # the caller stopped early (time budget, error): drop queued shards
            for fut in pending:
                fut.cancel()


def _ray_results(jobs: list[tuple[dict[str, Any], int, int]], address: str | None
                 ) -> Iterator[ShardResult]:
    import ray  # optional extra, imported only when asked

    if not ray.is_initialized():
        ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
    remote = ray.remote(_shard_job)
    refs = [remote.remote(job) for job in jobs]
    for ref in refs:
        yield ray.get(ref)


def generate_dataset(
    out_dir: str | os.PathLike[str],
    config: DatagenConfig | str = "cpu",
    workers: int = 1,
    backend: str = "local",
    ray_address: str | None = None,
    progress: bool = True,
    max_shards: int | None = None,
    max_seconds: float | None = None,
) -> dict[str, Path]:
    """Generate (or continue) a dataset: ``OUT/pick``, ``OUT/feas``, ``OUT/qual`` shard dirs.

    Parameters
    ----------
    out_dir : path
        Output directory (created if missing).
    config : DatagenConfig or str
        Recipe, or a preset name (:func:`datagen_preset`).
    workers : int
        Local worker processes (``backend="local"``; 1 = in-process).
    backend : {"local", "ray"}
        ``"ray"`` submits shards as Ray tasks (needs the ``ray`` extra).
    ray_address : str, optional
        Address of an existing Ray cluster (default: start a local one).
    progress : bool
        tqdm progress bar over shards.
    max_shards : int, optional
        Stop after this many new shards in this call (resumable).
    max_seconds : float, optional
        Write no new shard once this many wall seconds have passed in this call (shards
        being computed then are dropped; resumable): "generate as much as fits".

    Returns
    -------
    dict
        Net name -> shard directory.

    Raises
    ------
    ValueError
        Bad arguments, or an existing directory written with another config.
    """
    if isinstance(config, str):
        config = datagen_preset(config)
    if not isinstance(config, DatagenConfig):
        raise ValueError(f"config must be a DatagenConfig or preset name, got {type(config)}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an int >= 1, got {workers!r}")
    if backend not in ("local", "ray"):
        raise ValueError(f"backend must be 'local' or 'ray', got {backend!r}")
    if max_shards is not None and not (isinstance(max_shards, int) and max_shards >= 1):
        raise ValueError(f"max_shards must be an int >= 1 or None, got {max_shards!r}")
    if max_seconds is not None and not max_seconds > 0:
        raise ValueError(f"max_seconds must be > 0 or None, got {max_seconds!r}")
    out = Path(out_dir)
    writers = _writers(out, config)
    start = min(w.num_shards for w in writers.values())
    stop = config.n_shards if max_shards is None else min(config.n_shards, start + max_shards)
    any_writer = writers["pick"]
    cfg_dict = config.to_dict()
    jobs = [(cfg_dict, s, any_writer.shard_seed(s)) for s in range(start, stop)]
    results: Iterator[ShardResult]
    if backend == "ray":
        results = _ray_results(jobs, ray_address)
    else:
        results = _local_results(jobs, workers)
    previous = read_summary(out).get("runs", []) if start else []
    states_before = config.configs_per_env * min(start * config.envs_per_shard, config.n_envs)
    bar = _progress(progress, total=config.n_envs * config.configs_per_env,
                    initial=states_before)
    t0 = time.perf_counter()
    new_states, cpu_seconds = 0, 0.0
    run: dict[str, Any] = {"first_shard": start, "workers": workers, "backend": backend}
    for index, samples, seconds in results:
        lo, hi = _shard_envs(config, index)
        n_states = (hi - lo) * config.configs_per_env
        # Only deterministic facts go into the manifests (so a dataset regenerated from the
        # same seed has the same manifests and fingerprint); timings go into the summary.
        meta = {"env_range": [lo, hi], "n_states": n_states}
        for net, writer in writers.items():
            if writer.num_shards != index:  # this net already has the shard (earlier run)
                continue
            writer.set_meta(meta)
            for img, map_, y in samples[net]:
                writer.add(img, map_, y)
            writer.flush()
        new_states += n_states
        cpu_seconds += seconds
        wall = time.perf_counter() - t0
        run.update(shards=index - start + 1, states=new_states,
                   wall_seconds=round(wall, 2), worker_cpu_seconds=round(cpu_seconds, 2),
                   states_per_s=round(new_states / max(wall, 1e-9), 3),
                   states_per_cpu_s=round(new_states / max(cpu_seconds, 1e-9), 3),
                   load_average=[round(x, 2) for x in os.getloadavg()])
        _write_summary(out, config, writers, [*previous, run])
        bar.update(n_states)
        bar.set_postfix(states_per_s=f"{run['states_per_s']:.2f}",
                        pick_samples=writers["pick"].num_samples)
        if max_seconds is not None and wall >= max_seconds and index + 1 < stop:
            run["stopped"] = f"time budget {max_seconds:g} s"
            _write_summary(out, config, writers, [*previous, run])
            close = getattr(results, "close", None)
            if close is not None:
                close()
            break
    bar.close()
    if not (out / SUMMARY_NAME).is_file():
        _write_summary(out, config, writers, previous)
    if progress and new_states:
        print(f"datagen: {new_states} new states in {run['wall_seconds']:.1f} s = "
              f"{run['states_per_s']:.2f} states/s ({run['states_per_cpu_s']:.2f} per worker "
              f"CPU-second; {workers} worker(s), {backend}; load average "
              f"{run['load_average'][0]:.2f})")
    return {net: w.directory for net, w in writers.items()}


def _progress(enabled: bool, total: int, initial: int) -> Any:
    if enabled:
        from tqdm.auto import tqdm

        return tqdm(total=total, initial=initial, desc="datagen", unit="state")

    class _Null:
        def update(self, n: int) -> None:
            """No-op."""

        def set_postfix(self, **_: Any) -> None:
            """No-op."""

        def close(self) -> None:
            """No-op."""

    return _Null()


# ============================================================================ CLI
def configure(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``maner datagen`` (the CLI's pluggable-subcommand contract)."""
    parser.description = (
        "Generate MANER training data (paper IV-B) for the pick, feas and qual networks into "
        "OUT/pick, OUT/feas, OUT/qual. Re-running the same command resumes."
    )
    parser.add_argument("--preset", default="cpu", choices=list(PRESET_NAMES),
                        help="network preset fixing the resolution and default sizes")
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory")
    parser.add_argument("--envs", type=int, metavar="N", help="environments (N)")
    parser.add_argument("--configs", type=int, metavar="K", help="configurations per env (K)")
    parser.add_argument("--envs-per-shard", type=int, metavar="E")
    parser.add_argument("--seed", type=int, metavar="S", help="base seed")
    parser.add_argument("--labels", nargs="+", metavar="KEY=VALUE",
                        help="label constants (LabelConfig fields), e.g. route_factor=1.0 or "
                             "mode=paper; default: the efficient teacher's")
    parser.add_argument("--workers", type=int, default=max(1, (os.cpu_count() or 1)),
                        metavar="N", help="local worker processes (default: cores)")
    parser.add_argument("--backend", choices=("local", "ray"), default="local")
    parser.add_argument("--ray-address", metavar="ADDR")
    parser.add_argument("--max-shards", type=int, metavar="N",
                        help="stop after N new shards (resumable)")
    parser.add_argument("--max-minutes", type=float, metavar="M",
                        help="write no new shard after M minutes (resumable)")
    parser.add_argument("--no-progress", action="store_true")
    parser.set_defaults(run=_run)


def _run(args: argparse.Namespace) -> int:
    overrides = {k: v for k, v in (("n_envs", args.envs), ("configs_per_env", args.configs),
                                   ("envs_per_shard", args.envs_per_shard),
                                   ("seed", args.seed)) if v is not None}
    try:
        if args.labels:
            overrides["labels"] = parse_label_overrides(args.labels)
        config = datagen_preset(args.preset, **overrides)
        dirs = generate_dataset(args.out, config, workers=args.workers, backend=args.backend,
                                ray_address=args.ray_address, progress=not args.no_progress,
                                max_shards=args.max_shards,
                                max_seconds=None if args.max_minutes is None
                                else 60.0 * args.max_minutes)
    except ValueError as exc:
        print(f"maner datagen: error: {exc}")
        return 2
    for net, d in dirs.items():
        print(f"{net}: {d}")
    summary = read_summary(args.out)
    print(f"states: {summary['states']} of {summary['states_total']} "
          f"(shards {summary['shards_done']} of {summary['shards_total']}); samples "
          + ", ".join(f"{k} {v}" for k, v in summary["samples"].items()))
    if summary.get("runs"):
        last = summary["runs"][-1]
        if last.get("states"):
            print(f"rate (this call): {last['states_per_s']:.2f} states/s, "
                  f"{last['states_per_cpu_s']:.2f} states per worker CPU-second")
    print(f"fingerprint: {summary['fingerprint']}")
    return 0


def main_datagen(argv: list[str] | None = None) -> int:
    """``maner datagen`` as a function: ``main_datagen(["--preset", "cpu", "--out", DIR])``."""
    parser = argparse.ArgumentParser(prog="maner datagen")
    configure(parser)
    args = parser.parse_args(argv)
    return int(args.run(args) or 0)

