"""The ``linn-bench`` command line.

Every sub-command reports bad input as one line naming what was wrong and what is allowed, exits
with code 2, and prints no traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import tasks
from linn_bench import api
from linn_bench.core import paths
from linn_bench.core.errors import UsageError
from linn_bench.core.overwrite import refuse_nonempty_dir
from linn_bench.core.paths import SEED_LIMIT
from linn_bench.data import get_dataset, resolve_data_config
from linn_bench.data.collect import dataset_path, load_cached
from linn_bench.experiment import config, identify
from linn_bench.experiment import run as experiment
from linn_bench.experiment.run import check_writable_dir
from linn_bench.methods.registry import all_methods, dynamics_methods, get_method, plugin_errors
from linn_bench.reports import leaderboard, plots
from linn_bench.reproduction import run as reproduce
from linn_bench.sweeps import executors
from linn_bench.sweeps import report as sweep_report
from linn_bench.sweeps.jobs import MAX_JOBS, expand
from linn_bench.sweeps.schedule import format_report, run_sweep
from linn_bench.sweeps.spec import load_spec
from linn_bench.sweeps.table import check_same_spec
from linn_bench.training import refit
from linn_bench.training import train as training
from linn_bench.viewer.webviewer import DEFAULT_BIND, DEFAULT_GRPC_PORT, DEFAULT_WEB_PORT

IDENTIFY_DATASETS = ("delan_character",)


class _Arms:
    """The registered arms as argparse ``choices``, read from ``tasks`` only when a task is parsed
    (importing the arm modules loads dm-control, which commands without a task do not need)."""

    def _names(self) -> tuple[str, ...]:
        return tasks.domain_names()

    def __contains__(self, name: object) -> bool:
        return name in self._names()

    def __iter__(self):
        return iter(self._names())


class _Methods:
    """The methods a name finds, as argparse ``choices``: built-in, installed plugins, and any
    ``package.module:attribute`` (loaded when it is parsed; a broken plugin is a one-line error)."""

    def __init__(self, learned_only: bool = False) -> None:
        self.learned_only = learned_only

    def _names(self) -> list[str]:
        return dynamics_methods() if self.learned_only else list(all_methods())

    def __contains__(self, name: object) -> bool:
        if not isinstance(name, str):
            return False
        if name in self._names():
            return True
        if ":" not in name and name not in plugin_errors():
            return False
        method = get_method(name)  # raises a one-line UsageError naming the plugin
        return not self.learned_only or method.name in dynamics_methods()

    def __iter__(self):
        return iter(self._names())


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit code 2."""

    def error(self, message: str) -> None:  # noqa: D401 - argparse's signature
        raise UsageError(f"{self.prog}: {message}")


def _seed(text: str) -> int:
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


def _minutes(text: str) -> float:
    """A positive number of minutes (``reproduce --budget-min``)."""
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"takes a positive number of minutes, got {text!r}")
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
    TASKS = _Arms()

    parser = _Parser(prog="linn-bench", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser, metavar="COMMAND")

    def common(p: argparse.ArgumentParser, seed: bool = True) -> None:
        if seed:
            p.add_argument("--seed", type=_seed, default=0, help="seed of every random draw (default 0)")
        p.add_argument("--results-dir", type=Path, default=Path("results"), help="root of the results tree")

    def into(p: argparse.ArgumentParser) -> None:
        p.add_argument("--into", choices=("yours", "reference"), default="yours",
                       help="yours: RESULTS_DIR/runs/ (default); reference: RESULTS_DIR/reference/runs/, the "
                            "committed reference (the maintainer's step that rebuilds it)")

    sub.add_parser("list", help="tasks and methods")
    p = sub.add_parser("collect", help="collect (or reuse) a task's dataset")
    p.add_argument("task", choices=TASKS)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="data.* overrides")
    common(p)
    p = sub.add_parser("train", help="train (or reuse) a method's model on a task's dataset")
    p.add_argument("task", choices=TASKS)
    p.add_argument("--method", required=True, choices=_Methods(learned_only=True))
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--episodes", nargs="+", type=Path, default=None, metavar="RUN_DIR_OR_MCAP",
                   help="also fit on these recorded closed-loop episodes (/joint_state, /command)")
    p.add_argument("--episodes-only", action="store_true", help="fit on the recorded episodes alone")
    p.add_argument("--out", type=Path, default=None,
                   help="checkpoint folder of a refit (default under models/); must be new or empty")
    p.add_argument("--force", action="store_true", help="with --out: write into a folder that holds files")
    common(p)
    p = sub.add_parser("reproduce", help="run the paper's experiments and write results/REPRODUCTION.md")
    p.add_argument("--quick", action="store_true", help="1 seed, short episodes (for tests)")
    p.add_argument("--workers", type=int, default=2, help="process pool size (default 2)")
    p.add_argument("--budget-min", type=_minutes, default=None,
                   help="start no new run after this many minutes; report what finished")
    p.add_argument("--report-only", action="store_true",
                   help="run nothing: write the report from the runs an earlier reproduce finished")
    p.add_argument("--out-dir", type=Path, default=None,
                   help="where REPRODUCTION.md and reproduction/ go (default: the results dir)")
    common(p, seed=False)
    p = sub.add_parser("config", help="print the resolved configuration as JSON")
    p.add_argument("task", choices=TASKS)
    p.add_argument("--method", required=True, choices=_Methods())
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--hash", action="store_true", help="print only the configuration hash (the run's folder name)")
    p = sub.add_parser("run", help="run a tracking episode (collects and trains when needed)")
    p.add_argument("task", choices=TASKS)
    p.add_argument("--method", required=True, choices=_Methods())
    p.add_argument("--duration", type=_seconds, default=None, help="episode length in seconds (default 20)")
    p.add_argument("--name", default=None, help="name the run's configuration folder instead of its hash")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any config key, VALUE as JSON (repeatable)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    into(p)
    common(p)
    p = sub.add_parser("identify", help="system identification on an external dataset")
    p.add_argument("dataset", choices=IDENTIFY_DATASETS)
    p.add_argument("--method", required=True, choices=_Methods(learned_only=True))
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    common(p)
    p = sub.add_parser("replay", help="build a Rerun recording of an episode")
    p.add_argument("path", type=Path, help="an episode.mcap or a run directory")
    p.add_argument("--save", type=Path, default=None, metavar="FILE.rrd")
    p.add_argument("--force", action="store_true", help="--save: replace FILE.rrd if it exists")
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
    which.add_argument("--sweep", metavar="NAME", default=None, help="the table of a sweep (sweeps/NAME/LEADERBOARD.md)")
    p.add_argument("--arm", metavar="NAME", default=None, help="only this arm's rows (LEADERBOARD.arm-NAME.md)")
    p.add_argument("--method", metavar="NAME", default=None, help="only this method's rows (LEADERBOARD.method-NAME.md)")
    p.add_argument("--reference", action="store_true",
                   help="only the reference's runs (the committed LEADERBOARD.md), leaving yours out")
    common(p, seed=False)
    p = sub.add_parser("plot", help="PNG figures of a run in the paper's style, or of a sweep (--sweep)")
    p.add_argument("path", type=Path, nargs="?", default=None, help="an episode.mcap or a run directory")
    p.add_argument("--sweep", metavar="NAME", default=None, help="each metric against each grid key of a sweep")
    p.add_argument("--out-dir", type=Path, default=None)
    p.add_argument("--force", action="store_true", help="replace figures that are there already")
    p.add_argument("--results-dir", type=Path, default=Path("results"), help="root of the results tree (--sweep)")
    p = sub.add_parser("sweep", help="run a sweep spec (a TOML file or a built-in: benchmark, robustness, arms, "
                                     "realism, realism-remedies)")
    p.add_argument("spec", help="a sweep TOML file, or the name of a built-in sweep")
    p.add_argument("--executor", choices=("pool", "ray"), default="pool",
                   help="pool: local processes (default); ray: Ray tasks, local or on --address")
    p.add_argument("--workers", type=_workers, default=None, help="tasks at once (default: every core)")
    p.add_argument("--address", default=None, help="an existing Ray cluster (with --executor ray)")
    p.add_argument("--storage", choices=("driver", "shared"), default="driver",
                   help="ray: files travel with the tasks (driver, default) or the results directory is shared")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--force", action="store_true",
                   help="replace the table of a sweep of the same name that a different spec made")
    p.add_argument("--max-jobs", type=_max_jobs, default=MAX_JOBS,
                   help=f"refuse a spec of more jobs than this (default {MAX_JOBS:,})")
    into(p)
    common(p, seed=False)
    return parser


def _workers(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--workers takes a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"--workers takes a whole number >= 1, got {text!r}")
    return value


def _max_jobs(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"--max-jobs takes a whole number >= 1, got {text!r}")
    return value


def _cmd_list(args: argparse.Namespace) -> None:
    print("tasks:")
    for domain in tasks.DOMAINS:
        print(f"  {domain:<14} {', '.join(tasks.task_names(domain))}")
    print("methods:")
    for m in all_methods().values():
        print(f"  {m.name:<14} {m.description}" + ("" if m.source == "built-in" else f" [{m.source}]"))
    print("identification datasets:")
    for name in IDENTIFY_DATASETS:
        print(f"  {name}")


def _cmd_collect(args: argparse.Namespace) -> None:
    overrides = config.parse_set(args.set)
    data = {}
    for key, value in overrides.items():
        if not key.startswith("data."):
            raise UsageError(f"collect takes only data.* keys in --set, got {key!r}")
        data[key[len("data."):]] = value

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
    cfg = config.resolve(args.task, args.method, config.parse_set(args.set))
    if args.episodes_only and not args.episodes:
        raise UsageError("--episodes-only needs --episodes RUN_DIR_OR_MCAP ...")
    if args.out is not None and not args.episodes:
        raise UsageError("--out is the folder of a refit: it needs --episodes RUN_DIR_OR_MCAP ...")
    if args.force and args.out is None:
        raise UsageError("train --force only applies to --out")
    experiment.check_writable_dir(args.results_dir)
    if args.episodes:
        if args.out is not None:  # a run's final_model/, a checkpoint, any folder of the user's: never written over
            refuse_nonempty_dir(args.out, args.force)
        _, train_json, folder = refit.refit(args.task, args.method, args.seed, cfg, args.episodes, args.results_dir,
                                            episodes_only=args.episodes_only, out_dir=args.out)
        print(training.format_train_table(train_json))
        print(f"wrote {folder}/ (start a run from it: --set control.init_from={folder})")
        return
    experiment.check_writable_dir(args.results_dir)
    _, train_json, reused = training.ensure_trained(args.task, args.method, args.seed, cfg, args.results_dir)
    print(training.format_train_table(train_json))
    folder = paths.model_dir(args.results_dir, args.task, get_method(args.method).model_method, args.seed, cfg)
    print(f"model {'reused from the cache' if reused else 'trained and cached'}: {folder}/")


def _cmd_config(args: argparse.Namespace) -> None:
    cfg = config.resolve(args.task, args.method, config.parse_set(args.set))
    print(paths.config_hash(cfg) if args.hash else json.dumps(cfg, indent=2))


def _cmd_run(args: argparse.Namespace) -> None:
    spec = api.spec(args.task, args.method, args.seed, config.parse_set(args.set), args.duration, args.name)
    reference = args.into == "reference"
    if reference:  # the maintainer's step: the committed reference tree
        result = experiment.run_spec(spec, args.results_dir, progress=not args.quiet, reference=True)
    else:
        result = api.run(spec, args.results_dir, progress=not args.quiet).raw
    print(experiment.format_summary(result))
    cache = result.get("model_cache")
    if cache is not None:
        print(f"model {'reused from the cache' if cache['reused'] else 'trained and cached'}: "
              f"{Path(args.results_dir) / cache['dir']}/")
    root = paths.tree_root(args.results_dir, reference)
    print(f"wrote {root / result['run_dir']}/ (configuration {result['config_hash']})")


def _cmd_identify(args: argparse.Namespace) -> None:
    overrides = config.parse_set(args.set)
    identify.resolve_identify_config(args.dataset, args.method, overrides)  # every option checked first
    check_writable_dir(args.results_dir)
    result = identify.identify(args.dataset, args.method, args.seed, args.results_dir, overrides)
    print(identify.format_identify_table(result))


def _cmd_reproduce(args: argparse.Namespace) -> None:
    experiment_dir = args.results_dir if args.out_dir is None else args.out_dir

    experiment.check_writable_dir(args.results_dir)
    experiment.check_writable_dir(experiment_dir, "--out-dir")
    if args.workers < 1:
        raise UsageError(f"--workers takes a whole number >= 1, got {args.workers}")
    path = reproduce.reproduce(args.results_dir, quick=args.quick, workers=args.workers, out_dir=args.out_dir,
                               budget_min=args.budget_min, report_only=args.report_only)
    print(f"wrote {path}")


def _cmd_replay(args: argparse.Namespace) -> None:
    given = [flag for flag, value, default in (("--port", args.port, DEFAULT_WEB_PORT),
                                               ("--grpc-port", args.grpc_port, DEFAULT_GRPC_PORT),
                                               ("--bind", args.bind, DEFAULT_BIND)) if value != default]
    if given and not args.web:
        raise UsageError(f"replay: {', '.join(given)} only apply to --web")
    if args.force and args.save is None:
        raise UsageError("replay: --force only applies to --save FILE.rrd")
    from linn_bench.viewer import replay  # deferred: Rerun costs about 0.4 s to import

    out = replay.replay(args.path, save=args.save, web=args.web, bind=args.bind, port=args.port,
                        grpc_port=args.grpc_port, force=args.force)
    if out is not None:
        print(f"wrote {out}")


def _cmd_leaderboard(args: argparse.Namespace) -> None:
    if args.sweep is not None:
        if args.arm is not None or args.method is not None:
            raise UsageError("--arm and --method narrow the main leaderboard, not a sweep's (--sweep)")
        print(f"wrote {sweep_report.write_leaderboard(args.results_dir, args.sweep, _command_line())}")
        return
    md, _ = leaderboard.write_leaderboard(args.results_dir, _command_line(), every=args.all, config=args.config,
                                          arm=args.arm, method=args.method, reference=args.reference)
    suffix = md.name[len("LEADERBOARD"):-len(".md")]
    out = leaderboard.outputs(args.results_dir, suffix)
    note = ""
    if suffix.startswith(".yours"):
        note = " (your runs beside the reference; the reference's LEADERBOARD.md is left as it was)"
    elif suffix:
        note = " (a filtered view; the main LEADERBOARD.md is left as it was)"
    print(f"wrote {out.md}, {out.csv}, {out.joints} and {out.png}{note}")


def _command_line() -> str:
    return " ".join(["linn-bench", *sys.argv[1:]])


def _cmd_plot(args: argparse.Namespace) -> None:
    if (args.path is None) == (args.sweep is None):
        raise UsageError("plot takes a run (PATH) or --sweep NAME, one of the two")
    if args.sweep is not None:
        written = sweep_report.plot_sweep(args.results_dir, args.sweep, args.out_dir, force=args.force)
    else:
        written = plots.plot(args.path, args.out_dir, force=args.force)
    for path in written:
        print(f"wrote {path}")


def _cmd_sweep(args: argparse.Namespace) -> int:
    """Exit code 1 when a job failed (the others ran; the table records why)."""

    spec = load_spec(args.spec)
    check_writable_dir(args.results_dir)
    if not args.force:
        check_same_spec(spec, args.results_dir)  # another spec's table of the same name is never replaced
    # every job's configuration checked before a worker starts
    jobs = expand(spec, args.results_dir, args.max_jobs, reference=args.into == "reference")
    executor = executors.make_executor(args.executor, args.workers, args.address, args.storage)
    try:
        report = run_sweep(spec, args.results_dir, executor, progress=not args.quiet, command=_command_line(),
                           jobs=jobs, replace=args.force)
    finally:
        executor.close()
    print(format_report(report))
    return 1 if report.failed else 0


COMMANDS = {
    "list": _cmd_list, "collect": _cmd_collect, "train": _cmd_train, "config": _cmd_config, "run": _cmd_run,
    "identify": _cmd_identify, "replay": _cmd_replay, "leaderboard": _cmd_leaderboard, "plot": _cmd_plot,
    "reproduce": _cmd_reproduce,
    "sweep": _cmd_sweep,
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
        if getattr(args, "method", None) is not None:
            args.method = get_method(args.method).name  # a plugin's package.module:attribute -> its name
        code = COMMANDS[args.command](args)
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
    return code if isinstance(code, int) else 0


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
