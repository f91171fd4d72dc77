"""``maner train`` and ``maner datagen`` subcommands (the CLI's pluggable-subcommand contract),
and the one-command weights recipe.

``maner datagen --preset cpu --out DATA`` writes ``DATA/pick``, ``DATA/feas``, ``DATA/qual``
(:mod:`.datagen`); ``maner train --preset cpu --data DATA --out RUN`` trains the three networks on
them (:func:`.training.train`, resumable), one after the other or, with ``--parallel``, in one
process per network. Each network's best checkpoint lands in ``RUN/{net}_best.safetensors``.

``python -m maner_agents.maner.commands recipe --seed S --out DIR`` (``scripts/train_weights.sh``)
is the whole recipe of the shipped weights from one seed (:func:`recipe`): generate
``DIR/data`` -> train ``DIR/run`` -> quality on the validation split -> export
``DIR/weights`` (or ``--export``) with sidecars that record how they were made, plus
``DIR/recipe.json``. Every phase resumes, so re-running the command continues.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing as mp
from pathlib import Path
from typing import Any

from .config import NET_NAMES, PRESET_NAMES

__all__ = [
    "configure_datagen",
    "configure_train",
    "export_weights",
    "git_commit",
    "main_recipe",
    "main_train",
    "recipe",
    "train_all",
]


def configure_datagen(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``maner datagen`` (see :func:`.datagen.configure`)."""
    from .datagen import configure

    configure(parser)


def configure_train(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``maner train``."""
    parser.description = (
        "Train MANER's heatmap networks on a dataset from `maner datagen` (DATA/pick, "
        "DATA/feas, DATA/qual). Resumable: re-running continues after the last epoch."
    )
    parser.add_argument("--preset", default="cpu", choices=list(PRESET_NAMES))
    parser.add_argument("--data", required=True, metavar="DIR", help="dataset directory")
    parser.add_argument("--out", required=True, metavar="DIR", help="checkpoint directory")
    parser.add_argument("--nets", nargs="+", choices=list(NET_NAMES), default=list(NET_NAMES))
    parser.add_argument("--epochs", type=int, metavar="N", help="override the preset's epochs")
    parser.add_argument("--threads", type=int, metavar="N", help="torch threads per network")
    parser.add_argument("--device", help="auto / cpu / cuda[:N]")
    parser.add_argument("--label-weight", type=float, metavar="L",
                        help="override the preset's label_weight (0 = the paper's plain L2)")
    parser.add_argument("--rank-weight", type=float, metavar="MU",
                        help="override the preset's rank_weight (weight of the listwise "
                             "ranking term; 0 = L2 only)")
    parser.add_argument("--init-from", metavar="PATH",
                        help="warm start (fine-tune) from checkpoints: a directory with "
                             "{net}.safetensors or {net}_best.safetensors, e.g. "
                             "maner_agents/weights; ignored when OUT holds a resume state")
    parser.add_argument("--parallel", action="store_true",
                        help="train the networks at the same time, one process each")
    parser.add_argument("--export", metavar="DIR",
                        help="after training, copy the best checkpoints to DIR/{net}.safetensors "
                             "with JSON sidecars (e.g. maner_agents/weights)")
    parser.add_argument("--no-progress", action="store_true")
    parser.set_defaults(run=_run_train)


def _config(preset_name: str, epochs: int | None, threads: int | None,
            device: str | None, label_weight: float | None = None,
            seed: int | None = None, max_batches: int | None = None,
            val_batches: int | None = None, rank_weight: float | None = None) -> Any:
    from .config import preset

    cfg = preset(preset_name)
    over: dict[str, Any] = {}
    if max_batches is not None:
        over["max_batches_per_epoch"] = max_batches
    if val_batches is not None:
        over["val_max_batches"] = val_batches
    if seed is not None:
        over["seed"] = seed
    if epochs is not None:
        over["epochs"] = epochs
    if threads is not None:
        over["num_threads"] = threads
    if device is not None:
        over["device"] = device
    if label_weight is not None:
        over["label_weight"] = label_weight
    if rank_weight is not None:
        over["rank_weight"] = rank_weight
    return dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, **over))


def _train_one(job: tuple[str, str, str, Any, bool, str | None]) -> str:
    from .training import train

    net, data, out, cfg, progress, init_from = job
    return str(train(net, Path(data) / net, out, cfg, progress=progress, init_from=init_from))


def _check_nets(nets: tuple[str, ...] | list[str]) -> list[str]:
    """``nets`` as a list, or ``ValueError`` unless it is a non-empty set of distinct names from
    :data:`NET_NAMES`."""
    nets = list(nets)
    if not nets or len(set(nets)) != len(nets) or any(n not in NET_NAMES for n in nets):
        raise ValueError(f"nets must be a non-empty subset of {list(NET_NAMES)} without "
                         f"repeats, got {nets}")
    return nets


def train_all(
    data_dir: str | Path,
    out_dir: str | Path,
    preset_name: str = "cpu",
    nets: tuple[str, ...] | list[str] = NET_NAMES,
    epochs: int | None = None,
    threads: int | None = None,
    device: str | None = None,
    parallel: bool = False,
    progress: bool = True,
    label_weight: float | None = None,
    init_from: str | Path | None = None,
    seed: int | None = None,
    max_batches: int | None = None,
    val_batches: int | None = None,
    rank_weight: float | None = None,
) -> dict[str, Path]:
    """Train several networks on ``data_dir/{net}``; returns net -> best checkpoint path.

    ``label_weight``, ``rank_weight``, ``seed`` (init, shuffle, augmentation and split),
    ``max_batches``
    (per epoch) and ``val_batches`` override the preset's; ``init_from`` warm-starts every
    network (see :func:`.training.train`).

    Raises
    ------
    ValueError
        Unknown net names, a missing dataset, or the errors of :func:`.training.train`.
    """
    nets = _check_nets(nets)
    for n in nets:
        if not (Path(data_dir) / n).is_dir():
            raise ValueError(f"dataset {Path(data_dir) / n} not found (run `maner datagen`)")
    cfg = _config(preset_name, epochs, threads, device, label_weight, seed, max_batches,
                  val_batches, rank_weight)
    init = None if init_from is None else str(init_from)
    jobs = [(n, str(data_dir), str(out_dir), cfg, progress and not parallel, init) for n in nets]
    if parallel and len(jobs) > 1:
        with mp.get_context("spawn").Pool(len(jobs)) as pool:
            paths = pool.map(_train_one, jobs)
    else:
        paths = [_train_one(j) for j in jobs]
    return {n: Path(p) for n, p in zip(nets, paths, strict=True)}


def _run_train(args: argparse.Namespace) -> int:
    try:
        best = train_all(args.data, args.out, args.preset, args.nets, args.epochs, args.threads,
                         args.device, args.parallel, not args.no_progress,
                         args.label_weight, args.init_from,
                         rank_weight=args.rank_weight)
    except ValueError as exc:
        print(f"maner train: error: {exc}")
        return 2
    for net, path in best.items():
        print(f"{net}: {path}")
    if args.export:
        extra = _train_provenance(args)
        for net, path in export_weights(args.out, args.data, args.export, args.nets,
                                        extra=extra).items():
            print(f"exported {net}: {path}")
    return 0


def _train_provenance(args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    """Sidecar fields of a ``maner train --export``: how the weights were made (command line,
    git commit, torch, train config, and the sha256 of the checkpoint each net started from)."""
    import sys

    import torch

    from .training import _init_path

    cfg = _config(args.preset, args.epochs, args.threads, args.device, args.label_weight,
                  rank_weight=args.rank_weight)
    command = (["maner", "train", *args.argv] if hasattr(args, "argv")
               else [Path(sys.argv[0]).name, *sys.argv[1:]])
    common = {"command": command,
              "git": git_commit(), "torch": torch.__version__, "preset": args.preset}
    out: dict[str, dict[str, Any]] = {}
    for net in args.nets:
        init = None
        if args.init_from is not None:
            path = _init_path(args.init_from, net)
            init = {"path": str(path), **_checkpoint_record(path)}
        out[net] = {"train": {**common, "init_from": init},
                    "train_config": cfg.train.to_dict()}
    return out


def export_weights(
    run_dir: str | Path,
    data_dir: str | Path,
    out_dir: str | Path,
    nets: tuple[str, ...] | list[str] = NET_NAMES,
    extra: dict[str, dict[str, Any]] | None = None,
) -> dict[str, Path]:
    """Copy ``run_dir/{net}_best.safetensors`` to ``out_dir/{net}.safetensors`` + a JSON sidecar.

    The sidecar ``out_dir/{net}.json`` holds the ``sha256`` of the copied file (verified when it
    is loaded), the checkpoint metadata (net config, epoch, step,
    val loss, the sha256 of the data manifest it was trained on), the dataset's sample count and
    generator config, the training log summary (epochs, wall time, final train / val loss) and
    ``extra[net]`` (e.g. quality figures).

    Raises
    ------
    ValueError
        If a best checkpoint or dataset manifest is missing.
    """
    import json
    import shutil

    from .checkpoint import file_sha256, info_to_dict, read_checkpoint_info
    from .dataset import manifest_hash, read_manifest
    from .training import read_log

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    done: dict[str, Path] = {}
    for net in nets:
        src = Path(run_dir) / f"{net}_best.safetensors"
        if not src.is_file():
            raise ValueError(f"no best checkpoint {src} (train first)")
        info = read_checkpoint_info(src)
        data = Path(data_dir) / net
        manifest = read_manifest(data)
        log = read_log(run_dir, net)
        dst = out / f"{net}.safetensors"
        shutil.copyfile(src, dst)
        meta = info_to_dict(info)
        meta["path"] = dst.name
        sidecar = {
            **meta,
            "sha256": file_sha256(dst),  # checked on load (checkpoint.verify_checksum)
            "data_manifest_sha256_current": manifest_hash(data),
            "samples": sum(s["n_samples"] for s in manifest["shards"]),
            "generator_config": manifest["generator_config"],
            "epochs_run": len(log),
            "train_seconds": round(sum(r["seconds"] for r in log), 1),
            "final_train_loss": log[-1]["train_loss"] if log else None,
            "final_val_loss": log[-1]["val_loss"] if log else None,
            "log": log,
            **(extra or {}).get(net, {}),
        }
        (out / f"{net}.json").write_text(json.dumps(sidecar, indent=1, sort_keys=True) + "\n")
        done[net] = dst
    return done


def git_commit(path: str | Path | None = None) -> dict[str, Any]:
    """``{"commit", "dirty"}`` of the git checkout holding ``path`` (default: this package).

    ``dirty`` is whether tracked files under the package roots (``maner_env``,
    ``maner_agents``, ``baselines``) differ from the commit; both are ``None`` outside git.
    """
    import subprocess

    root = Path(path) if path is not None else Path(__file__).resolve().parents[2]

    def git(*args: str) -> str | None:
        try:
            res = subprocess.run(["git", "-C", str(root), *args], capture_output=True,
                                 text=True, timeout=20, check=False)
        except (OSError, subprocess.SubprocessError):
            return None
        return res.stdout.strip() if res.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    if commit is None:
        return {"commit": None, "dirty": None}
    status = git("status", "--porcelain", "--untracked-files=no", "--", "maner_env",
                 "maner_agents", "baselines")
    return {"commit": commit, "dirty": None if status is None else bool(status)}


def recipe(
    out_dir: str | Path,
    seed: int = 0,
    preset_name: str = "cpu",
    n_envs: int | None = None,
    configs_per_env: int | None = None,
    epochs: int | None = None,
    workers: int = 2,
    threads: int = 1,
    parallel: bool = True,
    export: str | Path | None = None,
    quality_limit: int | None = None,
    progress: bool = True,
    max_shards: int | None = None,
    command: list[str] | None = None,
    init_from: str | Path | None = None,
    datagen_minutes: float | None = None,
    max_batches: int | None = None,
    val_batches: int | None = None,
    labels: list[str] | tuple[str, ...] | None = None,
    rank_weight: float | None = None,
    nets: tuple[str, ...] | list[str] | None = None,
) -> dict[str, Any]:
    """The weights recipe from one seed: generate -> train -> quality -> export (resumable).

    Parameters
    ----------
    out_dir : path
        Work directory: ``data/`` (dataset), ``run/`` (training), ``weights/`` (export, unless
        ``export``), ``recipe.json`` (this function's record).
    seed : int
        Seed of the data (``DatagenConfig.seed``) and of training (init, shuffle,
        augmentation, split: ``TrainConfig.seed``).
    preset_name : str
        Network + data preset (``"cpu"`` or ``"paper"``).
    n_envs, configs_per_env : int, optional
        Override the data preset's sizes (``None``: the preset's, 1,000 x 20 for ``cpu``).
    epochs : int, optional
        Override the preset's epochs.
    workers : int
        Data generation processes.
    threads : int
        Torch threads per training process.
    parallel : bool
        Train the three networks at the same time, one process each.
    export : path, optional
        Where the weights and sidecars go (default ``out_dir/weights``; the package's are
        ``maner_agents/weights``).
    quality_limit : int, optional
        Score only the first N validation samples per network.
    progress : bool
        Progress bars.
    max_shards : int, optional
        Generate at most this many new shards in this call, then train on what exists (for a
        run that must stop early; the record says how many states were used).
    command : list of str, optional
        The command line to record.
    init_from : path, optional
        Warm start (fine-tune) every network from a folder of checkpoints (e.g. the shipped
        weights); the record keeps the sha256 of each file and its sidecar's ``recipe`` (so a
        chain of recipes stays traceable). ``None``: from scratch, a function of the seed alone.
    datagen_minutes : float, optional
        Stop generating new shards after this many minutes in this call (then train on what
        exists; the record says how many states were used).
    max_batches, val_batches : int, optional
        ``TrainConfig.max_batches_per_epoch`` / ``val_max_batches`` overrides (epochs of at
        most this many training batches; validation on the first this-many batches).
    labels : list of str, optional
        ``KEY=VALUE`` overrides of the label constants the data is made with
        (:func:`.datagen_config.parse_label_overrides`; ``None``: the efficient teacher's).
    rank_weight : float, optional
        ``TrainConfig.rank_weight`` override (the listwise ranking term of the loss).
    nets : list of str, optional
        Train and export only these networks (default: all three). The others' checkpoints come
        from ``init_from`` (required then): the quality phase scores them from there, and they
        are not exported.

    Returns
    -------
    dict
        The record written to ``out_dir/recipe.json``: seed, preset, data config and
        fingerprint, per-network manifest sha256, steps and epochs, git commit, torch
        version, quality figures and table, wall seconds per phase, load averages.
    """
    import json
    import os
    import time

    import torch

    from .config import preset as get_preset
    from .datagen import datagen_preset, dataset_fingerprint, generate_dataset, read_summary
    from .datagen_config import parse_label_overrides
    from .quality import quality, quality_table
    from .training import read_log

    nets = _check_nets(NET_NAMES if nets is None else nets)
    if set(nets) != set(NET_NAMES) and init_from is None:
        raise ValueError(f"a recipe of {nets} only needs --init-from: the other networks' "
                         "checkpoints are scored from there")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data, run = out / "data", out / "run"
    weights = Path(export) if export is not None else out / "weights"
    record: dict[str, Any] = {"seed": seed, "preset": preset_name, "command": command,
                              "git": git_commit(), "torch": torch.__version__, "phases": {},
                              "init_from": _init_record(init_from), "nets": nets}

    def phase(name: str, t0: float) -> None:
        record["phases"][name] = {"wall_seconds": round(time.perf_counter() - t0, 1),
                                  "load_average_end": [round(x, 2) for x in os.getloadavg()]}

    t0 = time.perf_counter()
    record["load_average_start"] = [round(x, 2) for x in os.getloadavg()]
    over = {k: v for k, v in (("n_envs", n_envs), ("configs_per_env", configs_per_env))
            if v is not None}
    if labels:
        over["labels"] = parse_label_overrides(labels)
    dcfg = datagen_preset(preset_name, seed=seed, **over)
    generate_dataset(data, dcfg, workers=workers, progress=progress, max_shards=max_shards,
                     max_seconds=None if datagen_minutes is None else 60.0 * datagen_minutes)
    phase("datagen", t0)
    summary = read_summary(data)
    record["data"] = {
        "config": dcfg.to_dict(), "fingerprint": dataset_fingerprint(data),
        "manifest_sha256": summary["manifest_sha256"], "states": summary["states"],
        "states_total": summary["states_total"], "samples": summary["samples"],
        "label_code": summary["label_code"], "rate": summary["runs"][-1] if summary["runs"]
        else None,
    }
    t1 = time.perf_counter()
    train_all(data, run, preset_name, nets, epochs, threads, None, parallel, progress,
              init_from=init_from, seed=seed, max_batches=max_batches,
              val_batches=val_batches, rank_weight=rank_weight)
    phase("train", t1)
    tcfg = _config(preset_name, epochs, threads, None, None, seed, max_batches,
                   val_batches, rank_weight).train
    record["train_config"] = tcfg.to_dict()
    record["net_config"] = get_preset(preset_name).net.to_dict()
    record["training"] = {}
    for net in nets:
        log = read_log(run, net)
        best = min(log, key=lambda r: r["val_loss"]) if log else {}
        record["training"][net] = {
            "epochs_run": len(log), "steps": log[-1]["step"] if log else 0,
            "best_epoch": best.get("epoch"), "best_val_loss": best.get("val_loss"),
            "train_seconds": round(sum(r["seconds"] for r in log), 1),
            "train_samples_per_s": [r.get("train_samples_per_s") for r in log],
        }
    t2 = time.perf_counter()
    scored = run
    if set(nets) != set(NET_NAMES):
        scored = _mixed_weights(out / "quality_weights", run, Path(init_from), nets)
    figures = quality(data, scored, quality_limit, tcfg)
    phase("quality", t2)
    record["quality"] = figures
    record["quality_table"] = quality_table(figures)
    record["wall_seconds_total"] = round(time.perf_counter() - t0, 1)
    common = {"recipe": {k: record[k] for k in ("seed", "preset", "command", "git", "torch",
                                                "nets", "wall_seconds_total", "phases",
                                                "init_from")},
              "train_config": record["train_config"],
              "data_fingerprint": record["data"]["fingerprint"],
              "data_states": record["data"]["states"],
              "label_code": record["data"]["label_code"],
              "quality": figures}
    t3 = time.perf_counter()
    export_weights(run, data, weights, nets,
                   extra={n: {**common, "training": record["training"][n]} for n in nets})
    phase("export", t3)
    record["weights"] = str(weights)
    (out / "recipe.json").write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    return record


def _mixed_weights(folder: Path, run: Path, init_from: Path,
                   nets: list[str]) -> Path:
    """A folder of checkpoints for the quality phase of a partial recipe: the trained ``nets``
    from ``run``, the others from ``init_from`` (copies, replaced on every call)."""
    import shutil

    from .checkpoint import find_checkpoint

    folder.mkdir(parents=True, exist_ok=True)
    for net in NET_NAMES:
        src = (run / f"{net}_best.safetensors" if net in nets
               else find_checkpoint(init_from, net))
        if src is None or not src.is_file():
            raise ValueError(f"no checkpoint of {net} for the quality phase in "
                             f"{run if net in nets else init_from}")
        shutil.copyfile(src, folder / f"{net}_best.safetensors")
    return folder


def _checkpoint_record(path: Path) -> dict[str, Any]:
    """File name, sha256 and (if its sidecar has one) the ``recipe`` of a starting checkpoint."""
    import json

    from .checkpoint import file_sha256, sidecar_path

    entry: dict[str, Any] = {"file": path.name, "sha256": file_sha256(path)}
    side = sidecar_path(path)
    if side.is_file():
        try:
            entry["recipe"] = json.loads(side.read_text()).get("recipe")
        except (OSError, json.JSONDecodeError):
            entry["recipe"] = None
    return entry


def _init_record(init_from: str | Path | None) -> dict[str, Any] | None:
    """sha256 (and the sidecar's ``recipe``, if any) of each checkpoint a warm start uses."""
    from .checkpoint import find_checkpoint

    if init_from is None:
        return None
    folder = Path(init_from)
    out: dict[str, Any] = {"path": str(folder)}
    for net in NET_NAMES:
        found = find_checkpoint(folder, net) if folder.is_dir() else None
        if found is None:
            raise ValueError(f"init_from folder {folder} has no checkpoint for {net}")
        out[net] = _checkpoint_record(found)
    return out


def main_recipe(argv: list[str] | None = None) -> int:
    """``python -m maner_agents.maner.commands recipe --seed S --out DIR [...]``."""
    import sys

    parser = argparse.ArgumentParser(
        prog="python -m maner_agents.maner.commands recipe",
        description="Reproduce MANER's weights from a seed: generate data -> train pick, feas, "
                    "qual -> quality on the validation split -> export with sidecars. "
                    "Resumable.")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", required=True, metavar="DIR", help="work directory")
    parser.add_argument("--preset", default="cpu", choices=list(PRESET_NAMES))
    parser.add_argument("--envs", type=int, metavar="N", help="override the data preset's envs")
    parser.add_argument("--configs", type=int, metavar="K", help="configurations per env")
    parser.add_argument("--epochs", type=int, metavar="E", help="override the preset's epochs")
    parser.add_argument("--workers", type=int, default=2, help="data generation processes")
    parser.add_argument("--threads", type=int, default=1, help="torch threads per network")
    parser.add_argument("--sequential", action="store_true",
                        help="train the networks one after the other (default: in parallel)")
    parser.add_argument("--export", metavar="DIR",
                        help="weights destination (default DIR/weights; the package's: "
                             "maner_agents/weights)")
    parser.add_argument("--quality-limit", type=int, metavar="N")
    parser.add_argument("--max-shards", type=int, metavar="N",
                        help="generate at most N new shards in this call")
    parser.add_argument("--max-batches", type=int, metavar="B",
                        help="at most B training batches per epoch (checkpoint cadence)")
    parser.add_argument("--val-batches", type=int, metavar="B",
                        help="validate on the first B validation batches")
    parser.add_argument("--datagen-minutes", type=float, metavar="M",
                        help="generate new shards for at most M minutes, then train on them")
    parser.add_argument("--init-from", metavar="DIR",
                        help="fine-tune from these checkpoints (e.g. maner_agents/weights); "
                             "their sha256 go into the record")
    parser.add_argument("--labels", nargs="+", metavar="KEY=VALUE",
                        help="label constants of the data (LabelConfig fields), e.g. "
                             "route_factor=1.0")
    parser.add_argument("--rank-weight", type=float, metavar="MU",
                        help="override the preset's rank_weight (listwise ranking term)")
    parser.add_argument("--nets", nargs="+", choices=list(NET_NAMES),
                        help="train and export only these networks (needs --init-from for "
                             "the others)")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    try:
        rec = recipe(args.out, args.seed, args.preset, args.envs, args.configs, args.epochs,
                     args.workers, args.threads, not args.sequential, args.export,
                     args.quality_limit, not args.no_progress, args.max_shards,
                     command=["python", "-m", "maner_agents.maner.commands", "recipe",
                              *(sys.argv[2:] if argv is None else argv)],
                     init_from=args.init_from, datagen_minutes=args.datagen_minutes,
                     max_batches=args.max_batches, val_batches=args.val_batches,
                     labels=args.labels, rank_weight=args.rank_weight, nets=args.nets)
    except ValueError as exc:
        print(f"recipe: error: {exc}")
        return 2
    print(rec["quality_table"])
    for name, ph in rec["phases"].items():
        print(f"{name}: {ph['wall_seconds']:.1f} s (load average {ph['load_average_end'][0]})")
    print(f"total: {rec['wall_seconds_total'] / 60:.1f} min; {rec['data']['states']} states; "
          f"weights in {rec['weights']}; record {Path(args.out) / 'recipe.json'}")
    return 0


def main_train(argv: list[str] | None = None) -> int:
    """``maner train`` as a function: ``main_train(["--data", D, "--out", O])``."""
    parser = argparse.ArgumentParser(prog="maner train")
    configure_train(parser)
    args = parser.parse_args(argv)
    if argv is not None:
        args.argv = list(argv)
    return int(args.run(args) or 0)


if __name__ == "__main__":
    import sys

    if len(sys.argv) < 2 or sys.argv[1] != "recipe":
        sys.exit("usage: python -m maner_agents.maner.commands recipe --seed S --out DIR [...]")
    sys.exit(main_recipe(sys.argv[2:]))
