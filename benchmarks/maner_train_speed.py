"""Throughput of MANER's heatmap networks on this machine (forward+backward and inference).

Prints samples/s for a few candidate ``cpu`` preset configurations and for the paper config, so
the ``cpu`` preset choice (``maner_agents.maner.config``) is documented by measurement. Each
figure is the median over ``--repeats`` timed runs of ``--iters`` steps after one warm-up step.
Also prints the estimated time to train all three networks (pick, feas, qual) for the preset's
epochs on ``--samples`` samples (80 % used for training).

Usage::

    python benchmarks/maner_train_speed.py [--threads 2] [--repeats 3] [--iters 3] [--quick]
                                           [--cpu-only]
    python benchmarks/maner_train_speed.py --e2e-only --e2e 1000 --threads 1
    python benchmarks/maner_train_speed.py --variants [--repeats 5] [--nets pick qual]

``--variants`` measures what pays off for training the ``cpu`` preset on a CPU, *paired*: the
variants run interleaved (variant A, B, C, then A, B, C again ...) in one process on one
thread, so load changes hit them alike; figures are training samples per CPU-second (= per
idle core) and per wall second, median over repeats, with the load average before and after.
Variants: the plain model (contiguous NCHW, as before issue 13), channels-last, channels-last +
``torch.compile``, fewer tokens (p = 8: 12 x 12 = 144 tokens instead of 24 x 24), the streaming
loader alone (:class:`ShardStream` decoding + augmenting batches, 0 workers) and the input
normalisation alone, to show whether data loading or input preparation is a bottleneck (if they
are not, DataLoader workers and precomputed float inputs cannot pay).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from maner_agents.maner.config import NET_CHANNELS, NetConfig, in_channels, preset
from maner_agents.maner.dataset import ShardWriter
from maner_agents.maner.networks import (
    build_network,
    count_parameters,
    encode_map,
    normalize_input,
)
from maner_agents.maner.training import read_log, train


def _cand(size: int, p: int, d: int, depth: int, widths: tuple[int, ...]) -> NetConfig:
    return NetConfig(
        image_size=size, patch_size=p, d_model=d, depth=depth, heads=4, mlp_ratio=2.0,
        conv_widths=widths,
    )


CANDIDATES: dict[str, NetConfig] = {
    "96/p4 d64 L2 w(16,32) [cpu]": preset("cpu").net,
    "96/p4 d64 L3 w(16,32)": _cand(96, 4, 64, 3, (16, 32)),
    "96/p4 d96 L3 w(32,64)": _cand(96, 4, 96, 3, (32, 64)),
    "96/p4 d128 L4 w(32,64)": _cand(96, 4, 128, 4, (32, 64)),
    "120/p5 d96 L3 w(32,)": _cand(120, 5, 96, 3, (32,)),
    "120/p5 d128 L3 w(48,)": _cand(120, 5, 128, 3, (48,)),
}


def _time(fn, iters: int, repeats: int) -> tuple[float, float]:
    """Median (wall, process-CPU) seconds per call.

    On a shared, oversubscribed machine the CPU time of a single-threaded run approximates the
    wall time the same run would take on an idle core.
    """
    fn()  # warm-up
    walls, cpus = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(iters):
            fn()
        walls.append((time.perf_counter() - t0) / iters)
        cpus.append((time.process_time() - c0) / iters)
    return statistics.median(walls), statistics.median(cpus)


def measure(
    cfg: NetConfig, net: str, batch: int, iters: int, repeats: int
) -> tuple[float, float, float, float]:
    """Samples/s for one network and batch size: (train, inference) by wall and by CPU time."""
    model = build_network(net, cfg, seed=0)
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    x = torch.rand(batch, in_channels(net), cfg.image_size, cfg.image_size)
    y = torch.rand(batch, cfg.grid_size, cfg.grid_size)

    def train_step() -> None:
        model.train()
        opt.zero_grad(set_to_none=True)
        loss = torch.nn.functional.mse_loss(model(x), y)
        loss.backward()
        opt.step()

    @torch.no_grad()
    def infer() -> None:
        model.eval()
        model(x)

    w_train, c_train = _time(train_step, iters, repeats)
    w_inf, c_inf = _time(infer, iters, repeats)
    return batch / w_train, batch / w_inf, batch / c_train, batch / c_inf


def end_to_end(n_samples: int, threads: int) -> None:
    """Time one real epoch of :func:`train` per network with the cpu preset on random shards."""
    cfg = preset("cpu")
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, epochs=1,
                                                             num_threads=threads))
    size, grid = cfg.net.image_size, cfg.net.grid_size
    total = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        for net, (n_img, n_map) in NET_CHANNELS.items():
            rng = np.random.default_rng(0)
            data = Path(tmp) / net
            with ShardWriter(data, net, size, grid, shard_size=256) as w:
                for _ in range(n_samples):
                    w.add(rng.integers(0, 256, (n_img, size, size), dtype=np.uint8),
                          encode_map(rng.uniform(-1, 1, (n_map, size, size))),
                          rng.uniform(0, 1, (grid, grid)))
            t0 = time.perf_counter()
            train(net, data, Path(tmp) / f"out-{net}", cfg, progress=False)
            dt = time.perf_counter() - t0
            total += dt
            log = read_log(Path(tmp) / f"out-{net}", net)[-1]
            print(f"e2e {net}: 1 epoch on {n_samples} samples (80% train + val) "
                  f"{dt:.1f} s ({log['seconds']:.1f} s in the epoch loop)", flush=True)
    n_epochs = preset("cpu").train.epochs
    print(f"e2e cpu preset: {n_epochs} epochs x 3 nets on {n_samples} samples ~ "
          f"{total * n_epochs / 60:.1f} min")


def variants(nets: list[str], repeats: int, batch: int = 32) -> None:
    """Paired, interleaved training-step throughput of the speed-ups (see the module doc)."""
    import os

    from maner_agents.maner.dataset import ShardStream

    torch.set_num_threads(1)
    cfg = preset("cpu").net
    print(f"torch {torch.__version__}, 1 thread, batch {batch}, median of {repeats} paired "
          f"rounds; load average before {tuple(round(x, 2) for x in os.getloadavg())}")

    def make(net: str, channels_last: bool, compile_: bool, net_cfg: NetConfig = cfg):
        model = build_network(net, net_cfg, seed=0)
        if channels_last:
            model = model.to(memory_format=torch.channels_last)
        fwd = torch.compile(model) if compile_ else model
        opt = torch.optim.Adam(model.parameters(), lr=1e-4)
        x = torch.rand(batch, in_channels(net), net_cfg.image_size, net_cfg.image_size)
        if channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        y = torch.rand(batch, net_cfg.grid_size, net_cfg.grid_size)

        def step() -> None:
            model.train()
            opt.zero_grad(set_to_none=True)
            torch.nn.functional.mse_loss(fwd(x), y).backward()
            opt.step()

        step()
        step()  # warm-up (compilation for torch.compile)
        return step

    with tempfile.TemporaryDirectory() as tmp:
        steps: dict[str, object] = {}
        for net in nets:
            steps[f"{net}: plain (NCHW)"] = make(net, False, False)
            steps[f"{net}: channels-last"] = make(net, True, False)
            steps[f"{net}: channels-last + compile"] = make(net, True, True)
            # fewer tokens: p = 8 gives a 12 x 12 grid (144 tokens, 0.4 m patches)
            steps[f"{net}: channels-last, 144 tokens (p=8)"] = make(
                net, True, False, dataclasses.replace(cfg, patch_size=8, conv_widths=(16, 32, 32)))
            n_img, n_map = NET_CHANNELS[net]
            rng = np.random.default_rng(0)
            size, grid = cfg.image_size, cfg.grid_size
            with ShardWriter(Path(tmp) / net, net, size, grid, shard_size=64) as w:
                for _ in range(256):
                    w.add(rng.integers(0, 256, (n_img, size, size), dtype=np.uint8),
                          encode_map(rng.uniform(-1, 1, (n_map, size, size))),
                          rng.uniform(0, 1, (grid, grid)))
            stream = ShardStream(Path(tmp) / net, batch_size=batch, window=4, augment=True)

            def load(stream: ShardStream = stream) -> None:
                for _ in stream:
                    pass

            steps[f"{net}: loader only (ShardStream)"] = (load, stream.num_samples)
            first = next(iter(stream))

            def norm(batch: dict = first) -> None:
                img = batch["img"] if batch["img"].shape[1] else None
                normalize_input(img, batch["map"]).contiguous(memory_format=torch.channels_last)

            steps[f"{net}: input normalisation only"] = (norm, first["y"].shape[0])
        rates: dict[str, list[tuple[float, float]]] = {k: [] for k in steps}
        for _ in range(repeats):
            for name, fn in steps.items():
                fn, n = fn if isinstance(fn, tuple) else (fn, batch)
                t0, c0 = time.perf_counter(), time.process_time()
                fn()
                rates[name].append((n / (time.process_time() - c0),
                                    n / (time.perf_counter() - t0)))
    print(f"{'variant':40s} {'samples/cpu-s':>13s} {'samples/s':>10s} {'x plain':>8s}")
    base = 0.0
    for name, r in rates.items():
        cpu = statistics.median(v[0] for v in r)
        wall = statistics.median(v[1] for v in r)
        if "plain" in name:
            base = cpu
        print(f"{name:40s} {cpu:13.1f} {wall:10.1f} {cpu / base:8.2f}")
    print(f"load average after {tuple(round(x, 2) for x in os.getloadavg())}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--iters", type=int, default=3)
    parser.add_argument("--samples", type=int, default=3000)
    parser.add_argument("--quick", action="store_true", help="batch 32 only, skip paper config")
    parser.add_argument("--cpu-only", action="store_true",
                        help="only the cpu preset's networks (no other candidate configs)")
    parser.add_argument("--e2e", type=int, default=0, metavar="N",
                        help="also time one real training epoch per net on N random samples")
    parser.add_argument("--e2e-only", action="store_true", help="skip the micro-benchmarks")
    parser.add_argument("--variants", action="store_true",
                        help="paired speed-ups: plain vs channels-last vs compile, loader")
    parser.add_argument("--nets", nargs="+", default=["pick", "feas", "qual"],
                        choices=["pick", "feas", "qual"])
    args = parser.parse_args()
    if args.variants:
        variants(args.nets, args.repeats)
        return
    if args.e2e_only:
        end_to_end(args.e2e or 1000, args.threads)
        return
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, "
          f"median of {args.repeats} x {args.iters} steps")
    batches = (32,) if args.quick else (32, 64)
    print(f"{'config':32s} {'net':5s} {'params':>8s} {'batch':>5s} {'train/s':>9s} "
          f"{'infer/s':>9s} {'train/cpu-s':>11s} {'infer/cpu-s':>11s}")
    sec_train = sec_infer = 0.0  # seconds per sample summed over the cpu preset's three nets
    cpu_train = cpu_infer = 0.0  # same by process CPU time
    candidates = {k: v for k, v in CANDIDATES.items() if "[cpu]" in k or not args.cpu_only}
    for name, cfg in candidates.items():
        for net in ("pick", "feas", "qual") if "[cpu]" in name else ("pick",):
            for batch in batches:
                tr, inf, ctr, cinf = measure(cfg, net, batch, args.iters, args.repeats)
                n_par = count_parameters(build_network(net, cfg, seed=0))
                print(f"{name:32s} {net:5s} {n_par:8d} {batch:5d} {tr:9.1f} {inf:9.1f} "
                      f"{ctr:11.1f} {cinf:11.1f}", flush=True)
                if "[cpu]" in name and batch == 32:
                    sec_train += 1.0 / tr
                    sec_infer += 1.0 / inf
                    cpu_train += 1.0 / ctr
                    cpu_infer += 1.0 / cinf
    if sec_train > 0:
        p = preset("cpu")
        n_val = int(round(args.samples * p.train.val_fraction))
        est = (sec_train * (args.samples - n_val) + sec_infer * n_val) * p.train.epochs
        print(f"cpu preset (wall-clock rates): est. {est / 60:.1f} min to train pick+feas+qual "
              f"for {p.train.epochs} epochs on {args.samples} samples (batch 32)")
        est_cpu = (cpu_train * (args.samples - n_val) + cpu_infer * n_val) * p.train.epochs
        print(f"cpu preset (CPU-time rates, i.e. per idle core at this thread count): est. "
              f"{est_cpu / 60:.1f} min")
    if not args.quick:
        cfg = preset("paper").net
        tr, inf, ctr, cinf = measure(cfg, "pick", 2, 1, 1)
        print(f"{'paper 480/p20 d512 L6':32s} {'pick':5s} "
              f"{count_parameters(build_network('pick', cfg, seed=0)):8d} {2:5d} "
              f"{tr:9.2f} {inf:9.2f} {ctr:11.2f} {cinf:11.2f}")
    if args.e2e:
        end_to_end(args.e2e, args.threads)


if __name__ == "__main__":
    main()
