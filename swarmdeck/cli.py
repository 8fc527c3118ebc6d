"""The ``swarmdeck`` command line: train and evaluate without any server."""

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from swarmdeck.config import field_types, parse_assignment
from swarmdeck.env.config import SCENARIOS, EnvConfig


def _overrides(pairs: list[str], algo: str) -> dict[str, Any]:
    from swarmdeck.algos import CONFIGS

    types = {**field_types(EnvConfig)}
    if algo in CONFIGS:
        types.update(field_types(CONFIGS[algo]))
    return dict(parse_assignment(pair, types) for pair in pairs)


def cmd_train(args: argparse.Namespace) -> int:
    from swarmdeck.train import FileReporter, TrainSpec, stop_on_interrupt, train

    overrides = _overrides(args.set, args.algo)
    if args.episodes is not None:
        overrides["episodes"] = args.episodes
    if args.threads is not None:
        from swarmdeck.scheduler import set_threads

        set_threads(args.threads)
    spec = TrainSpec(
        algo=args.algo,
        scenario=args.scenario,
        seed=args.seed,
        overrides=overrides,
        out=Path(args.out),
        checkpoint_on_stop=True,
    )
    from swarmdeck.algos import learner_config
    from swarmdeck.algos.configs import check_pairing
    from swarmdeck.env.config import scenario_config

    config, env_overrides = learner_config(spec.algo, spec.overrides)
    check_pairing(
        config, scenario_config(spec.scenario, **{**env_overrides, **config.env_overrides()})
    )
    reporter = FileReporter(spec.out, config.episodes, quiet=args.quiet)
    try:
        with stop_on_interrupt(reporter, "swarmdeck train"):
            summary = train(spec, reporter, resume=args.resume)
    finally:
        reporter.close()
    print(json.dumps(summary))
    if summary["episodes"] < config.episodes:
        print(
            f"swarmdeck train: stopped after {summary['episodes']:,} of {config.episodes:,} "
            f"episodes; `--resume` with the same arguments continues from {spec.out}",
            file=sys.stderr,
        )
        return 130
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    from swarmdeck.algos.configs import ClassicalConfig
    from swarmdeck.evaluate import evaluate

    types = {**field_types(EnvConfig), **field_types(ClassicalConfig)}
    overrides = dict(parse_assignment(pair, types) for pair in args.set)
    if args.episodes < 1:
        raise ValueError(f"episodes: expected integer >= 1, got {args.episodes}")
    checkpoint = Path(args.checkpoint) if args.checkpoint else None
    report = evaluate(
        args.episodes,
        checkpoint=checkpoint,
        algo=args.algo,
        scenario=args.scenario,
        seed=args.seed,
        overrides=overrides,
    )
    if args.json:
        print(json.dumps(report))
    else:
        for metric in (
            "capture_rate",
            "tec",
            "uav_conflicts",
            "efficiency",
            "reward",
            "decision_ms",
        ):
            figure = report[metric]
            print(f"{metric:>14}: {figure['mean']:.4f} ± {figure['ci95']:.4f}")
    return 0


def cmd_diagnose(args: argparse.Namespace) -> int:
    from swarmdeck.diagnose import describe, diagnose

    report = diagnose(Path(args.checkpoint), args.episodes, seed=args.seed)
    print(json.dumps(report) if args.json else describe(report))
    return 0


def cmd_planner_filter(args: argparse.Namespace) -> int:
    from swarmdeck.planner_filter import describe, planner_filter

    report = planner_filter(Path(args.checkpoint), args.episodes, args.seed, args.noise)
    print(json.dumps(report) if args.json else describe(report))
    return 0


PLUGINS = "swarmdeck.commands"


def _plugin(name: str) -> Callable[[list[str]], int] | None:
    """A subcommand another installed package registers (``serve``, ``worker``), found by
    entry point so that this package never imports the server."""
    from importlib.metadata import entry_points

    for point in entry_points(group=PLUGINS, name=name):
        command: Callable[[list[str]], int] = point.load()
        return command
    return None


def _checkpoint_report(
    sub: "argparse._SubParsersAction[argparse.ArgumentParser]",
    name: str,
    help: str,
    episodes: int,
) -> argparse.ArgumentParser:
    """A subcommand that plays fresh episodes of a checkpoint's policy and reports on them."""
    parser = sub.add_parser(name, help=help)
    parser.add_argument(
        "--checkpoint", required=True, help="a run folder written by swarmdeck train"
    )
    parser.add_argument("--episodes", type=int, default=episodes)
    parser.add_argument("--seed", type=int, default=777)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``swarmdeck`` command."""
    parser = argparse.ArgumentParser(
        prog="swarmdeck",
        description=__doc__,
        epilog="With the server extra installed: swarmdeck serve (the experiment server with a "
        "local worker), swarmdeck worker (a worker for a remote server).",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    train = sub.add_parser("train", help="train MADDPG or CMD-MADDPG on a scenario")
    train.add_argument("--algo", required=True, choices=["maddpg", "cmd-maddpg"])
    train.add_argument("--scenario", default="3a2o", choices=sorted(SCENARIOS))
    train.add_argument("--episodes", type=int)
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--out", required=True)
    train.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override any algorithm or environment field",
    )
    train.add_argument("--resume", action="store_true", help="continue from --out's checkpoint")
    train.add_argument(
        "--threads",
        type=int,
        help="torch threads (default: torch's, one per core); 1 where other jobs share the "
        "cores, whose threads would otherwise wait on each other",
    )
    train.add_argument("--quiet", action="store_true")
    train.set_defaults(func=cmd_train)
    ev = sub.add_parser("eval", help="evaluate a checkpoint or the classical planner")
    source = ev.add_mutually_exclusive_group(required=True)
    source.add_argument("--checkpoint", help="a run folder written by swarmdeck train")
    source.add_argument("--algo", choices=["classical"])
    ev.add_argument("--scenario", choices=sorted(SCENARIOS))
    ev.add_argument("--episodes", type=int, default=100)
    ev.add_argument("--seed", type=int, default=12345)
    ev.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override an environment field (or a classical planner field)",
    )
    ev.add_argument("--json", action="store_true", help="print one JSON object")
    ev.set_defaults(func=cmd_eval)
    diag = _checkpoint_report(
        sub, "diagnose", "a checkpoint's zone entries, and whether its critic foresaw them", 1000
    )
    diag.set_defaults(func=cmd_diagnose)
    pf = _checkpoint_report(
        sub,
        "planner-filter",
        "where near the zones a checkpoint's critic would take the classical planner's move",
        200,
    )
    pf.add_argument(
        "--noise", type=float, default=0.0, help="exploration noise std of the moves flown"
    )
    pf.set_defaults(func=cmd_planner_filter)
    rep = sub.add_parser(
        "reproduce", help="the paper's comparison -> docs/results.md", add_help=False
    )
    rep.set_defaults(func=None)
    summ = sub.add_parser(
        "summary",
        help="every report's recorded runs on one page -> docs/summary.md",
        add_help=False,
    )
    summ.set_defaults(func=None)
    raw = sys.argv[1:] if argv is None else argv
    plugin = _plugin(raw[0]) if raw else None
    if plugin is not None:
        return plugin(raw[1:])
    if raw[:1] in (["reproduce"], ["summary"]):
        from swarmdeck import reproduce, summary

        run = reproduce.main if raw[0] == "reproduce" else summary.main
        try:
            return run(raw[1:])
        except ValueError as err:
            print(f"swarmdeck: error: {err}", file=sys.stderr)
            return 2
    args = parser.parse_args(argv)
    try:
        code: int = args.func(args)
    except ValueError as err:
        print(f"swarmdeck: error: {err}", file=sys.stderr)
        return 2
    return code


if __name__ == "__main__":
    raise SystemExit(main())
