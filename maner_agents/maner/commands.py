"""``maner train`` and ``maner datagen`` subcommands (the CLI's pluggable-subcommand contract).

``maner datagen --preset cpu --out DATA`` writes ``DATA/pick``, ``DATA/feas``, ``DATA/qual``
(:mod:`.datagen`); ``maner train --preset cpu --data DATA --out RUN`` trains the three networks on
them (:func:`.training.train`, resumable), one after the other or, with ``--parallel``, in one
process per network. Each network's best checkpoint lands in ``RUN/{net}_best.safetensors``.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing as mp
from pathlib import Path
from typing import Any

from .config import NET_NAMES, PRESET_NAMES

__all__ = ["configure_datagen", "configure_train", "export_weights", "main_train", "train_all"]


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
            device: str | None, label_weight: float | None = None) -> Any:
    from .config import preset

    cfg = preset(preset_name)
    over: dict[str, Any] = {}
    if epochs is not None:
        over["epochs"] = epochs
    if threads is not None:
        over["num_threads"] = threads
    if device is not None:
        over["device"] = device
    if label_weight is not None:
        over["label_weight"] = label_weight
    return dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, **over))


def _train_one(job: tuple[str, str, str, Any, bool, str | None]) -> str:
    from .training import train

    net, data, out, cfg, progress, init_from = job
    return str(train(net, Path(data) / net, out, cfg, progress=progress, init_from=init_from))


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
) -> dict[str, Path]:
    """Train several networks on ``data_dir/{net}``; returns net -> best checkpoint path.

    ``label_weight`` overrides the preset's; ``init_from`` warm-starts every network (see
    :func:`.training.train`).

    Raises
    ------
    ValueError
        Unknown net names, a missing dataset, or the errors of :func:`.training.train`.
    """
    nets = list(nets)
    bad = [n for n in nets if n not in NET_NAMES]
    if bad or not nets:
        raise ValueError(f"nets must be a non-empty subset of {list(NET_NAMES)}, got {nets}")
    for n in nets:
        if not (Path(data_dir) / n).is_dir():
            raise ValueError(f"dataset {Path(data_dir) / n} not found (run `maner datagen`)")
    cfg = _config(preset_name, epochs, threads, device, label_weight)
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
                         args.label_weight, args.init_from)
    except ValueError as exc:
        print(f"maner train: error: {exc}")
        return 2
    for net, path in best.items():
        print(f"{net}: {path}")
    if args.export:
        for net, path in export_weights(args.out, args.data, args.export, args.nets).items():
            print(f"exported {net}: {path}")
    return 0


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


def main_train(argv: list[str] | None = None) -> int:
    """``maner train`` as a function: ``main_train(["--data", D, "--out", O])``."""
    parser = argparse.ArgumentParser(prog="maner train")
    configure_train(parser)
    args = parser.parse_args(argv)
    return int(args.run(args) or 0)
