"""The ``linn-bench`` command line.

Every sub-command reports bad input as one line naming what was wrong and what is allowed, exits
with code 2, and prints no traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from linn_bench.errors import UsageError
from linn_bench.webviewer import DEFAULT_BIND, DEFAULT_GRPC_PORT, DEFAULT_WEB_PORT

TASKS = ("two_joint", "three_joint")
IDENTIFY_DATASETS = ("delan_character",)


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit code 2."""

    def error(self, message: str) -> None:  # noqa: D401 - argparse's signature
        raise UsageError(f"{self.prog}: {message}")


def _seed(text: str) -> int:
    from linn_bench.paths import SEED_LIMIT

    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value < SEED_LIMIT:
        raise argparse.ArgumentTypeError(f"--seed takes a whole number in [0, 2^32) = [0, {SEED_LIMIT}), got {text!r}")
    return value


def _seconds(text: str) -> float:
    """A number of seconds; its range is checked with the rest of the configuration (``episode.duration``)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"takes a number of seconds, got {text!r}") from None
    return value


def _port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"takes a port number 0..65535 (0 = any free port), got {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"takes a port number 0..65535 (0 = any free port), got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The parser of every sub-command."""
    from linn_bench.methods import METHODS, dynamics_methods

    parser = _Parser(prog="linn-bench", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser, metavar="COMMAND")

    def common(p: argparse.ArgumentParser, seed: bool = True) -> None:
        if seed:
            p.add_argument("--seed", type=_seed, default=0, help="seed of every random draw (default 0)")
        p.add_argument("--results-dir", type=Path, default=Path("results"), help="root of the results tree")

    sub.add_parser("list", help="tasks and methods")
    p = sub.add_parser("collect", help="collect (or reuse) a task's dataset")
    p.add_argument("task", choices=TASKS)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="data.* overrides")
    common(p)
    p = sub.add_parser("train", help="train (or reuse) a method's model on a task's dataset")
    p.add_argument("task", choices=TASKS)
    p.add_argument("--method", required=True, choices=dynamics_methods())
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    common(p)
    p = sub.add_parser("config", help="print the resolved configuration as JSON")
    p.add_argument("task", choices=TASKS)
    p.add_argument("--method", required=True, choices=list(METHODS))
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--hash", action="store_true", help="print only the configuration hash (the run's folder name)")
    p = sub.add_parser("run", help="run a tracking episode (collects and trains when needed)")
    p.add_argument("task", choices=TASKS)
    p.add_argument("--method", required=True, choices=list(METHODS))
    p.add_argument("--duration", type=_seconds, default=None, help="episode length in seconds (default 20)")
    p.add_argument("--name", default=None, help="name the run's configuration folder instead of its hash")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any config key, VALUE as JSON (repeatable)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    common(p)
    p = sub.add_parser("identify", help="system identification on an external dataset")
    p.add_argument("dataset", choices=IDENTIFY_DATASETS)
    p.add_argument("--method", required=True, choices=dynamics_methods())
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    common(p)
    p = sub.add_parser("replay", help="build a Rerun recording of an episode")
    p.add_argument("path", type=Path, help="an episode.mcap or a run directory")
    p.add_argument("--save", type=Path, default=None, metavar="FILE.rrd")
    p.add_argument("--web", action="store_true", help="serve the web viewer and print the URL to open")
    p.add_argument("--port", type=_port, default=DEFAULT_WEB_PORT,
                   help=f"--web: the viewer's HTTP port (default {DEFAULT_WEB_PORT}, 0 = any free)")
    p.add_argument("--grpc-port", type=_port, default=DEFAULT_GRPC_PORT,
                   help=f"--web: the port the viewer reads the recording from (default {DEFAULT_GRPC_PORT}, 0 = any free)")
    p.add_argument("--bind", default=DEFAULT_BIND, metavar="ADDRESS",
                   help=f"--web: address to listen on (default {DEFAULT_BIND}: this machine only; 0.0.0.0 shares it)")
    p = sub.add_parser("leaderboard", help="aggregate every result.json into LEADERBOARD.md and leaderboard.csv")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--all", action="store_true", help="every configuration, not only the defaults")
    which.add_argument("--config", metavar="HASH", default=None, help="only runs of this configuration hash (or --name)")
    common(p, seed=False)
    p = sub.add_parser("plot", help="PNG figures of a run in the paper's style")
    p.add_argument("path", type=Path, help="an episode.mcap or a run directory")
    p.add_argument("--out-dir", type=Path, default=None)
    return parser


def _cmd_list(args: argparse.Namespace) -> None:
    import tasks
    from linn_bench.methods import METHODS

    print("tasks:")
    for domain in tasks.DOMAINS:
        print(f"  {domain:<14} {', '.join(tasks.task_names(domain))}")
    print("methods:")
    for m in METHODS.values():
        print(f"  {m.name:<14} {m.description}")
    print("identification datasets:")
    for name in IDENTIFY_DATASETS:
        print(f"  {name}")


def _cmd_collect(args: argparse.Namespace) -> None:
    from linn_bench import config
    from linn_bench.data import get_dataset, resolve_data_config
    from linn_bench.data.collect import dataset_path

    overrides = config.parse_set(args.set)
    data = {}
    for key, value in overrides.items():
        if not key.startswith("data."):
            raise UsageError(f"collect takes only data.* keys in --set, got {key!r}")
        data[key[len("data."):]] = value
    from linn_bench.data.collect import load_cached
    from linn_bench.experiment import check_writable_dir

    cfg = resolve_data_config(args.task, data)
    check_writable_dir(args.results_dir)
    path = dataset_path(args.task, cfg, args.seed, args.results_dir)
    reused = load_cached(args.task, cfg, args.seed, path) is not None
    ds = get_dataset(args.task, cfg, args.seed, args.results_dir)
    r = ds.meta["ranges"]
    print(f"dataset   {path} ({'reused from the cache' if reused else 'collected and cached'})")
    print(f"samples   {ds.n_samples} (train {ds.split['train'][1] - ds.split['train'][0]}, "
          f"test {ds.split['test'][1] - ds.split['test'][0]}), restarts {ds.meta['restarts']}")
    print(f"q range   {[round(v, 3) for v in r['q_min']]} .. {[round(v, 3) for v in r['q_max']]} rad")
    print(f"qd range  {[round(v, 3) for v in r['qd_min']]} .. {[round(v, 3) for v in r['qd_max']]} rad/s")
    print(f"collected in {ds.meta['collect_s']:.2f} s")


def _cmd_train(args: argparse.Namespace) -> None:
    from linn_bench import config, training

    from linn_bench import experiment, paths
    from linn_bench.methods import get_method

    cfg = config.resolve(args.task, args.method, config.parse_set(args.set))
    experiment.check_writable_dir(args.results_dir)
    _, train_json, reused = training.ensure_trained(args.task, args.method, args.seed, cfg, args.results_dir)
    print(training.format_train_table(train_json))
    folder = paths.model_dir(args.results_dir, args.task, get_method(args.method).model_method, args.seed, cfg)
    print(f"model {'reused from the cache' if reused else 'trained and cached'}: {folder}/")


def _cmd_config(args: argparse.Namespace) -> None:
    from linn_bench import config

    from linn_bench import paths

    cfg = config.resolve(args.task, args.method, config.parse_set(args.set))
    print(paths.config_hash(cfg) if args.hash else json.dumps(cfg, indent=2))


def _cmd_run(args: argparse.Namespace) -> None:
    from linn_bench import config, experiment

    result = experiment.run(args.task, args.method, args.seed, config.parse_set(args.set), args.duration,
                            args.results_dir, progress=not args.quiet, name=args.name)
    print(experiment.format_summary(result))
    cache = result.get("model_cache")
    if cache is not None:
        print(f"model {'reused from the cache' if cache['reused'] else 'trained and cached'}: "
              f"{Path(args.results_dir) / cache['dir']}/")
    print(f"wrote {Path(args.results_dir) / result['run_dir']}/ (configuration {result['config_hash']})")


def _cmd_identify(args: argparse.Namespace) -> None:
    from linn_bench import config, identify

    from linn_bench.experiment import check_writable_dir

    overrides = config.parse_set(args.set)
    identify.resolve_identify_config(args.dataset, args.method, overrides)  # every option checked first
    check_writable_dir(args.results_dir)
    result = identify.identify(args.dataset, args.method, args.seed, args.results_dir, overrides)
    print(identify.format_identify_table(result))


def _cmd_replay(args: argparse.Namespace) -> None:
    from linn_bench import replay

    given = [flag for flag, value, default in (("--port", args.port, DEFAULT_WEB_PORT),
                                               ("--grpc-port", args.grpc_port, DEFAULT_GRPC_PORT),
                                               ("--bind", args.bind, DEFAULT_BIND)) if value != default]
    if given and not args.web:
        raise UsageError(f"replay: {', '.join(given)} only apply to --web")
    out = replay.replay(args.path, save=args.save, web=args.web, bind=args.bind, port=args.port,
                        grpc_port=args.grpc_port)
    if out is not None:
        print(f"wrote {out}")


def _cmd_leaderboard(args: argparse.Namespace) -> None:
    from linn_bench import leaderboard

    md, csv = leaderboard.write_leaderboard(args.results_dir, " ".join(["linn-bench", *sys.argv[1:]]),
                                            every=args.all, config=args.config)
    print(f"wrote {md} and {csv}")


def _cmd_plot(args: argparse.Namespace) -> None:
    from linn_bench import plots

    for path in plots.plot(args.path, args.out_dir):
        print(f"wrote {path}")


COMMANDS = {
    "list": _cmd_list, "collect": _cmd_collect, "train": _cmd_train, "config": _cmd_config, "run": _cmd_run,
    "identify": _cmd_identify, "replay": _cmd_replay, "leaderboard": _cmd_leaderboard, "plot": _cmd_plot,
}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``linn-bench`` console script; returns the exit code.

    SIGTERM is handled like Ctrl-C, so that a terminated run keeps its earlier result and its partial
    recording just as an interrupted one does.
    """
    import signal

    def _terminate(signum, frame):  # noqa: ARG001 - signal handler signature
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, _terminate)
    except ValueError:  # not the main thread
        previous = None
    try:
        args = build_parser().parse_args(argv)
        COMMANDS[args.command](args)
    except UsageError as err:
        message = " ".join(str(err).split())
        print(message if message.startswith("linn-bench") else f"linn-bench: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("linn-bench: interrupted", file=sys.stderr)
        return 130
    except OSError as err:
        print(f"linn-bench: error: {describe_os_error(err)}", file=sys.stderr)
        return 2
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return 0


def describe_os_error(err: OSError) -> str:
    """One line for an operating-system error: what failed, on which path, and what to do."""
    import errno

    where = " -> ".join(str(f) for f in (err.filename, err.filename2) if f is not None)
    what = err.strerror or str(err) or type(err).__name__
    hint = {
        errno.ENOSPC: "free some space or pass another --results-dir",
        errno.EDQUOT: "free some space or pass another --results-dir",
        errno.EACCES: "pass a directory you can write to",
        errno.EROFS: "pass a directory you can write to",
        errno.ENOTDIR: "a file is where a directory belongs",
        errno.EISDIR: "a directory is where a file belongs",
    }.get(err.errno, "")
    return f"{what}{': ' + where if where else ''}" + (f" ({hint})" if hint else "")


if __name__ == "__main__":
    sys.exit(main())
