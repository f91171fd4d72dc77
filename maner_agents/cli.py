"""The ``maner`` command line (entry point ``maner = "maner_agents.cli:main"``).

Subcommands
-----------
``maner bench``
    Benchmark policies side by side on seeded episodes; writes ``DIR/episodes.jsonl``,
    ``summary.json``, ``tables.md``, CSV tables, PNG plots and ``report.html``; resumes when
    re-run; prints the tables, the wall time and whether the run separates its policies.
``maner list``
    Registered policies and built-in suites.
``maner report DIR [--html]``
    Recompute ``summary.json``, tables and plots of a results directory from its records;
    ``--html`` also writes ``DIR/report.html`` (``maner bench`` writes it unless ``--no-html``).
``maner train``, ``maner datagen``, ``maner render``
    Provided by other modules when they are installed (see :data:`SUBCOMMANDS`).

Adding a subcommand
-------------------
A subcommand lives in any module that defines ``configure(parser: argparse.ArgumentParser)
-> None``: it adds its arguments to ``parser`` and calls ``parser.set_defaults(run=fn)`` with
``fn(args: argparse.Namespace) -> int | None`` (the exit code). Register it either in
:data:`SUBCOMMANDS` below (``name: ("module.path:configure", "one-line help")``) or, from
another package, through the ``maner.commands`` entry-point group
(``name = "module.path:configure"``). Only the invoked subcommand's module is imported, so a
heavy module (torch...) costs nothing to the others; keep heavy imports inside ``fn`` anyway.

Bad arguments end with an argparse usage error (exit code 2, message on stderr), never a
traceback.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import importlib.util
import json
import os
import sys
import time
from collections.abc import Sequence
from typing import Any

__all__ = ["SUBCOMMANDS", "build_parser", "main"]

#: name -> (``"module.path:configure"``, one-line help). Modules are imported only when invoked.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "bench": ("maner_agents.cli:configure_bench",
              "benchmark policies on seeded episodes (paper Tables I-IV)"),
    "list": ("maner_agents.cli:configure_list", "list registered policies and built-in suites"),
    "report": ("maner_agents.cli:configure_report",
               "recompute summary, tables and plots of a results directory"),
    "train": ("maner_agents.maner.commands:configure_train", "train MANER's networks"),
    "datagen": ("maner_agents.maner.commands:configure_datagen",
                "generate MANER training data (inputs + paper IV-B labels)"),
    "render": (
        "maner_agents.maner.render_cmd:configure",
        "render an episode video with MANER's decision heatmaps",
    ),
}

ENTRY_POINT_GROUP = "maner.commands"


# ----------------------------------------------------------------------------- argument types
def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _nonneg_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (value > 0) or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


# ----------------------------------------------------------------------------- bench
def configure_bench(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``maner bench``."""
    from maner_agents.bench.suites import SUITES

    parser.description = (
        "Benchmark policies side by side on the same seeded episodes. A --suite gives the "
        "defaults; the other options override it (several --agents/--objects values give the "
        "cross product). Re-running the same command resumes: finished episodes are skipped."
    )
    parser.add_argument("--suite", choices=list(SUITES), help="built-in suite (see maner list)")
    parser.add_argument("--policies", nargs="+", metavar="POLICY",
                        help="registered names, module.path:factory, LABEL=module.path:factory "
                             "or sb3:PATH.zip")
    parser.add_argument("--agents", nargs="+", type=_positive_int, metavar="N",
                        help="numbers of robots")
    parser.add_argument("--objects", nargs="+", type=_positive_int, metavar="N",
                        help="numbers of objects")
    parser.add_argument("--episodes", type=_positive_int, metavar="N",
                        help="seeded episodes per configuration")
    parser.add_argument("--seed", type=_nonneg_int, metavar="S", help="base seed (default 0)")
    parser.add_argument("--out", metavar="DIR", help="results directory (default results/SUITE)")
    parser.add_argument("--workers", type=_positive_int, metavar="N",
                        help="parallel episodes (default: number of cores)")
    parser.add_argument("--backend", choices=("local", "ray"), default="local",
                        help="execution backend (ray needs the 'ray' extra)")
    parser.add_argument("--ray-address", metavar="ADDR",
                        help="existing Ray cluster (default: start a local one)")
    parser.add_argument("--env", nargs="+", action="extend", default=[], metavar="KEY=VALUE",
                        help="env config keywords for every configuration: several after one "
                             "--env or --env repeated (as in maner render), e.g. --env "
                             "task=sort arena_size=6.0; --env n_agents=N is --agents N")
    parser.add_argument("--reference", metavar="POLICY",
                        help="policy the paired ratios are relative to (default maner)")
    parser.add_argument("--time-limit", type=_positive_float, metavar="SECONDS",
                        help="cap on a policy's inference time per episode (default 120)")
    parser.add_argument("--time-limit-clock", choices=("wall", "cpu"),
                        help="clock of --time-limit: wall (default) or the CPU time of "
                             "policy.act (robust to a loaded machine)")
    parser.add_argument("--extend", action="store_true",
                        help="accept a changed run specification in an existing --out")
    parser.add_argument("--retry-errors", action="store_true",
                        help="re-run recorded episodes that ended in a policy or env error")
    parser.add_argument("--no-check", action="store_true",
                        help="do not build each policy once before running (the check catches "
                             "missing weights before any episode)")
    parser.add_argument("--no-lower-bound", action="store_true",
                        help="skip the oracle DT lower bound per episode")
    parser.add_argument("--no-plots", action="store_true", help="do not write PNG plots")
    parser.add_argument("--no-html", action="store_true",
                        help="do not write report.html (see maner report --html)")
    parser.add_argument("--no-gifs", action="store_true",
                        help="no replayed episode GIFs in report.html (one episode per policy)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(run=_run_bench, _parser=parser)


def _build_suite(args: argparse.Namespace, parser: argparse.ArgumentParser) -> Any:
    from maner_agents.bench.suites import Suite, get_suite, parse_env_overrides

    if args.suite is None and not args.policies:
        parser.error("give --suite NAME or --policies POLICY ... (see 'maner list')")
    base = get_suite(args.suite) if args.suite else Suite("custom", "custom run")
    try:
        env = parse_env_overrides(args.env)
    except ValueError as exc:
        parser.error(str(exc))
    counts = {"n_agents": args.agents, "n_objects": args.objects}
    for key, flag in (("n_agents", "--agents"), ("n_objects", "--objects")):
        if key not in env:
            continue
        value = env.pop(key)
        if counts[key] is not None:
            parser.error(f"give either {flag} or --env {key}=..., not both")
        values = value if isinstance(value, list) else [value]
        if not values or any(isinstance(v, bool) or not isinstance(v, int) or v < 1
                             for v in values):
            parser.error(f"--env {key}= must be an integer >= 1 (or a list of them), "
                         f"got {value!r}")
        counts[key] = values
    policies = tuple(args.policies) if args.policies else None
    try:
        suite = base.override(
            policies=policies, agents=counts["n_agents"], objects=counts["n_objects"],
            episodes=args.episodes,
            seed=args.seed, env=env or None, time_limit_s=args.time_limit,
            time_limit_clock=args.time_limit_clock, reference=args.reference,
        )
    except ValueError as exc:
        parser.error(str(exc))
    return suite


def _validate_configs(suite: Any, parser: argparse.ArgumentParser) -> None:
    try:
        from maner_env.config import EnvConfig
    except ImportError:  # pragma: no cover - the env package is part of this distribution
        return
    for config in suite.configs():
        try:
            EnvConfig.from_kwargs(**{k: tuple(v) if isinstance(v, list) else v
                                     for k, v in config.items()})
        except (ValueError, TypeError) as exc:
            parser.error(f"invalid env configuration {config}: {exc}")


def _run_bench(args: argparse.Namespace) -> int:
    parser: argparse.ArgumentParser = args._parser
    from maner_agents.bench.api import run_benchmark
    from maner_agents.bench.backends import BackendError
    from maner_agents.bench.results import ResultsFileError, SpecMismatchError
    from maner_agents.bench.runner import RunSpec
    from maner_agents.registry import PolicyError, resolve

    suite = _build_suite(args, parser)
    _validate_configs(suite, parser)
    try:
        specs = tuple(resolve(t) for t in suite.policies)
        for s in specs:
            s.load()  # fail fast, before any episode, if a policy cannot be imported
        spec = RunSpec(suite, specs, lower_bound=not args.no_lower_bound)
    except (PolicyError, ValueError) as exc:
        parser.error(str(exc))
    if not args.no_check:
        for s in specs:  # build each policy once: missing weights etc. fail before any episode
            try:
                policy = s.make()
            except Exception as exc:
                parser.error(f"policy {s.name!r} ({s.entry_point}) cannot be built: "
                             f"{type(exc).__name__}: {exc}")
            close = getattr(policy, "close", None)
            if callable(close):
                close()
    if spec.reference not in spec.policy_names:
        parser.error(f"--reference {spec.reference!r} is not among the policies "
                     f"{spec.policy_names}")
    if args.backend == "ray" and importlib.util.find_spec("ray") is None:
        parser.error("--backend ray needs Ray: pip install 'maner-gym[ray]'")
    if args.ray_address and args.backend != "ray":
        parser.error("--ray-address needs --backend ray")
    out = args.out or os.path.join("results", suite.name)
    t0 = time.perf_counter()
    try:
        result = run_benchmark(spec, out, backend=args.backend, workers=args.workers,
                               ray_address=args.ray_address, extend=args.extend,
                               progress=not args.no_progress, plots=not args.no_plots,
                               retry_errors=args.retry_errors, html=not args.no_html,
                               gifs=not args.no_gifs)
    except (SpecMismatchError, ResultsFileError) as exc:
        print(f"maner bench: error: {exc}", file=sys.stderr)
        return 2
    except BackendError as exc:
        print(f"maner bench: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("\nmaner bench: interrupted; finished episodes are saved in "
              f"{out}/episodes.jsonl - re-run the same command to resume.", file=sys.stderr)
        return 130
    wall = time.perf_counter() - t0
    tables_md = os.path.join(out, "tables.md")
    with open(tables_md, encoding="utf-8") as fh:
        sys.stdout.write(fh.read())
    from maner_agents.bench.backends import default_workers

    workers = args.workers or default_workers()
    print(f"\n{result.n_run} episode(s) run, {result.n_skipped} already recorded, "
          f"{result.n_planned} planned. Results in {out}/ "
          f"(episodes.jsonl, summary.json, tables.md, *.csv, *.png"
          f"{'' if args.no_html else ', report.html'}).")
    print(f"Wall time: {wall:.1f} s for {result.n_run} episode(s) on {workers} worker(s) "
          f"(maner bench {suite.name}, including tables, plots"
          f"{'' if args.no_html else ' and report.html'}).")
    print(_verdict(out, spec.policy_names))
    return 0


def _verdict(out: str, policies: list[str]) -> str:
    """The separation verdict of the run's records (``INDICATIVE ONLY: ...`` or all
    separated)."""
    from maner_agents.bench.results import ResultsDir
    from maner_agents.bench.separation import pairwise_separation, verdict

    records = ResultsDir(out).load_records()
    present = [p for p in policies if any(r["policy"] == p for r in records)]
    return verdict(pairwise_separation(records, present))


# ----------------------------------------------------------------------------- list
def configure_list(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``maner list``."""
    parser.add_argument("--json", action="store_true", help="machine-readable output")
    parser.set_defaults(run=_run_list)


def _run_list(args: argparse.Namespace) -> int:
    from maner_agents.bench.suites import SUITES
    from maner_agents.registry import list_specs

    policies = [{"name": s.name, "entry_point": s.entry_point, "kwargs": s.kwargs_dict,
                 "description": s.description} for s in list_specs()]
    suites = [{**s.to_dict(), "description": s.description, "n_episodes": s.n_episodes()}
              for s in SUITES.values()]
    if args.json:
        print(json.dumps({"policies": policies, "suites": suites}, indent=2))
        return 0
    print("Policies:")
    width = max(len(p["name"]) for p in policies)
    for p in policies:
        kw = f" {p['kwargs']}" if p["kwargs"] else ""
        print(f"  {p['name']:<{width}}  {p['entry_point']}{kw}")
        if p["description"]:
            print(f"  {'':<{width}}    {p['description']}")
    print("\nSuites:")
    width = max(len(s["name"]) for s in suites)
    for s in suites:
        print(f"  {s['name']:<{width}}  {s['description']}  [{s['n_episodes']} episodes: "
              f"{', '.join(s['policies'])}]")
    return 0


# ----------------------------------------------------------------------------- report
def configure_report(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``maner report``."""
    parser.add_argument("dir", metavar="DIR", help="results directory of maner bench")
    parser.add_argument("--no-plots", action="store_true", help="do not write PNG plots")
    parser.add_argument("--html", action="store_true",
                        help="also write DIR/report.html: one self-contained page with the "
                             "tables, plots, breakdowns and one replayed episode GIF per policy")
    parser.add_argument("--no-gifs", action="store_true",
                        help="with --html: no episode GIFs (they replay one episode per policy)")
    parser.set_defaults(run=_run_report, _parser=parser)


def _run_report(args: argparse.Namespace) -> int:
    from maner_agents.bench.api import report

    path = os.path.join(args.dir, "episodes.jsonl")
    if not os.path.exists(path):
        args._parser.error(f"{path} does not exist")
    if args.no_gifs and not args.html:
        args._parser.error("--no-gifs needs --html")
    from maner_agents.bench.results import ResultsFileError

    try:
        summary, files = report(args.dir, plots=not args.no_plots, html=args.html,
                                gifs=not args.no_gifs)
    except ResultsFileError as exc:
        print(f"maner report: error: {exc}", file=sys.stderr)
        return 2
    with open(os.path.join(args.dir, "tables.md"), encoding="utf-8") as fh:
        sys.stdout.write(fh.read())
    print(f"\n{summary['n_records']} episode records; wrote {len(files)} files in {args.dir}/")
    if args.html:
        print(f"HTML report: {os.path.join(args.dir, 'report.html')}")
    print(_verdict(args.dir, list(summary["policies"])))
    return 0


# ----------------------------------------------------------------------------- main
def _discover() -> dict[str, tuple[str, str]]:
    commands = dict(SUBCOMMANDS)
    try:
        for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
            commands.setdefault(ep.name, (ep.value, f"(plugin {ep.value})"))
    except Exception:  # broken metadata must not break the CLI
        pass
    return commands


def _load_configure(entry: str) -> Any:
    module_name, _, attr = entry.partition(":")
    module = importlib.import_module(module_name)
    return getattr(module, attr)


def _invoked(argv: Sequence[str], commands: dict[str, Any]) -> str | None:
    for token in argv:
        if token in ("-h", "--help", "--version"):
            return None
        if not token.startswith("-"):
            return token if token in commands else None
    return None


def build_parser(argv: Sequence[str] = ()) -> argparse.ArgumentParser:
    """The ``maner`` parser; only the subcommand named in ``argv`` is fully configured."""
    from maner_agents import __version__

    commands = _discover()
    invoked = _invoked(argv, commands)
    parser = argparse.ArgumentParser(
        prog="maner", description="MANER gym: multi-robot object rearrangement benchmark.")
    parser.add_argument("--version", action="version", version=f"maner-gym {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (entry, help_text) in commands.items():
        sp = sub.add_parser(name, help=help_text, description=help_text)
        if name != invoked:
            continue
        try:
            configure = _load_configure(entry)
        except (ImportError, AttributeError) as exc:
            sp.set_defaults(run=None, _unavailable=f"maner {name} is not available "
                                                   f"({entry}: {type(exc).__name__}: {exc})",
                            _parser=sp)
            sp.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
            continue
        configure(sp)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``maner`` command line; returns the exit code (2 for usage errors)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse usage errors and --help
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    unavailable = getattr(args, "_unavailable", None)
    if unavailable:
        args._parser.print_usage(sys.stderr)
        print(f"maner: error: {unavailable}", file=sys.stderr)
        return 2
    run = getattr(args, "run", None)
    if run is None:
        parser.print_usage(sys.stderr)
        print(f"maner: error: subcommand {args.command!r} did not set a run function",
              file=sys.stderr)
        return 2
    try:
        code = run(args)
    except SystemExit as exc:  # parser.error inside run functions
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    return int(code or 0)


if __name__ == "__main__":
    sys.exit(main())
