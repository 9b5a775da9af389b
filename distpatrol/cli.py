"""The `distpatrol` command line: simulate, config, render and bench subcommands."""

from __future__ import annotations

import argparse
import json
import sys
from datetime import datetime
from pathlib import Path

from distpatrol.config.errors import ConfigError

OVERRIDES_HELP = "dotted KEY=VALUE overrides, e.g. env.n_agents=6 env.benchmark=algae_bloom (see `distpatrol config describe`)"


def _formatter(prog: str) -> argparse.HelpFormatter:
    return argparse.ArgumentDefaultsHelpFormatter(prog, max_help_position=32)


def _add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, default=None, help="YAML config file (e.g. configs/local.yaml); none means the defaults")
    p.add_argument("overrides", nargs="*", default=[], help=OVERRIDES_HELP)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
    parser = argparse.ArgumentParser(
        prog="distpatrol",
        description="Distributed actor-learner training and simulation for lake-patrolling ASV fleets.",
        formatter_class=_formatter,
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    train = sub.add_parser("train", help="train the shared DQN fleet policy (backend local or ray)", formatter_class=_formatter)
    _add_config_args(train)
    train.add_argument("-o", "--out", type=Path, default=None, help="run folder (default: <run.out_dir>/<run.name>/<timestamp>)")
    train.add_argument("--resume", type=Path, default=None, metavar="RUN_DIR", help="continue the run in RUN_DIR from its newest checkpoint (its config.yaml, then --config and overrides)")
    train.set_defaults(func=_cmd_train)

    ev = sub.add_parser("evaluate", help="paired evaluation of policies and planners (Tables 8-9, Figs. 10-14)", formatter_class=_formatter)
    _add_config_args(ev)
    ev.add_argument("--policy", action="append", required=True, help="checkpoint|run folder|greedy|vrp|lawnmower|nrpp|random; repeat or comma-separate to compare")
    ev.add_argument("--estimator", default=None, help="importance estimator (overrides env.estimator)")
    ev.add_argument("--benchmark", default=None, choices=("shekel", "algae_bloom"), help="ground truth (overrides env.benchmark)")
    ev.add_argument("--episodes", type=int, default=None, help="episodes per method (default: evaluate.episodes)")
    ev.add_argument("--fleet-size", type=int, default=None, help="evaluate with this many agents (the policy may have trained with another)")
    ev.add_argument("-o", "--out", type=Path, default=None, help="output folder (default: <run.out_dir>/evaluate/<timestamp>)")
    ev.set_defaults(func=_cmd_evaluate)

    sim = sub.add_parser("simulate", help="run episodes with a random safe fleet and draw them", formatter_class=_formatter)
    _add_config_args(sim)
    sim.add_argument("-o", "--out", type=Path, default=None, help="output folder (default: <run.out_dir>/<run.name>/<timestamp>)")
    sim.set_defaults(func=_cmd_simulate)

    cfg = sub.add_parser("config", help="inspect configurations", formatter_class=_formatter)
    cfg_sub = cfg.add_subparsers(dest="config_command", required=True, metavar="ACTION")
    show = cfg_sub.add_parser("show", help="print the resolved config as YAML", formatter_class=_formatter)
    _add_config_args(show)
    show.set_defaults(func=_cmd_config_show)
    describe = cfg_sub.add_parser("describe", help="list every key with its type, default and meaning", formatter_class=_formatter)
    describe.set_defaults(func=_cmd_config_describe)

    render = sub.add_parser("render", help="draw pictures", formatter_class=_formatter)
    render_sub = render.add_subparsers(dest="render_command", required=True, metavar="WHAT")
    rb = render_sub.add_parser("benchmark", help="draw a ground-truth field (a strip of frames when dynamic)", formatter_class=_formatter)
    rb.add_argument("--benchmark", choices=("shekel", "algae_bloom"), default="algae_bloom", help="ground truth")
    rb.add_argument("--seed", type=int, default=0, help="episode seed")
    rb.add_argument("--map", default="ypacarai_south", help="lake map name or path")
    rb.add_argument("--dynamic", action="store_true", help="draw the evolving field as a strip of frames")
    rb.add_argument("--frames", type=int, default=6, help="frames in a dynamic strip")
    rb.add_argument("--every", type=int, default=40, help="env steps between dynamic frames")
    rb.add_argument("-o", "--out", type=Path, default=Path("benchmark.png"), help="PNG to write")
    rb.set_defaults(func=_cmd_render_benchmark)

    bench = sub.add_parser("bench", help="throughput benchmarks (last line: one JSON object)", formatter_class=_formatter)
    bench_sub = bench.add_subparsers(dest="bench_command", required=True, metavar="TARGET")
    be = bench_sub.add_parser("env", help="VecPatrolEnv agent-steps/s with a random safe fleet", formatter_class=_formatter)
    _add_config_args(be)
    be.add_argument("--steps", type=int, default=1500, help="vectorized steps to time")
    be.add_argument("--json", action="store_true", help="print only the JSON object")
    be.set_defaults(func=_cmd_bench_env)
    bl = bench_sub.add_parser("learner", help="double-DQN updates/s of the fast and paper presets", formatter_class=_formatter)
    bl.add_argument("--batch", type=int, default=64, help="transitions per update")
    bl.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    bl.add_argument("--updates", type=int, default=200, help="timed updates of the fast preset")
    bl.add_argument("--paper-updates", type=int, default=5, help="timed updates of the paper preset (0 skips it)")
    bl.add_argument("--device", default="cpu", choices=("cpu", "cuda", "auto"), help="torch device")
    bl.add_argument("--json", action="store_true", help="print only the JSON object")
    bl.set_defaults(func=_cmd_bench_learner)
    br = bench_sub.add_parser("replay", help="prioritized replay inserts/s and sample+update batches/s against a peer", formatter_class=_formatter)
    br.add_argument("--capacity", type=int, default=200_000, help="transitions held")
    br.add_argument("--batch", type=int, default=64, help="sample batch size")
    br.add_argument("--json", action="store_true", help="print only the JSON object")
    br.set_defaults(func=_cmd_bench_replay)
    bt = bench_sub.add_parser("transport", help="agent-transitions/s over Zenoh into the replay service, against raw Zenoh", formatter_class=_formatter)
    bt.add_argument("--seconds", type=float, default=4.0, help="publishing time of each phase")
    bt.add_argument("--lakes", type=int, default=16, help="lakes per StepBatch")
    bt.add_argument("--shared-memory", action="store_true", help="let Zenoh move messages through same-host shared memory instead of TCP")
    bt.add_argument("--json", action="store_true", help="print only the JSON object")
    bt.set_defaults(func=_cmd_bench_transport)
    bx = bench_sub.add_parser("e2e", help="the whole system on an embedded Ray: env, transport, replay and learner rates", formatter_class=_formatter)
    _add_config_args(bx)
    bx.add_argument("--seconds", type=float, default=120.0, help="measured seconds (after the warm-up)")
    bx.add_argument("--warmup", type=float, default=15.0, help="seconds before measuring")
    bx.add_argument("--json", action="store_true", help="print only the JSON object")
    bx.set_defaults(func=_cmd_bench_e2e)
    return parser


def _load(args: argparse.Namespace):
    from distpatrol.config.load import load_config
    from distpatrol.config.schema import ExperimentConfig

    return load_config(ExperimentConfig, args.config, args.overrides)


def _run_folder(cfg, out: Path | None, kind: str | None = None) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    return out or Path(cfg.run.out_dir) / (kind or cfg.run.name) / stamp


def _cmd_train(args: argparse.Namespace) -> int:
    from distpatrol.launch.train import train

    checkpoint = None
    if args.resume is not None:
        from distpatrol.learner.checkpoint import latest_checkpoint

        try:
            checkpoint = latest_checkpoint(args.resume)
        except FileNotFoundError as error:
            print(f"distpatrol: error: --resume: {error}", file=sys.stderr)
            return 2
        if args.config is None:
            args.config = args.resume / "config.yaml"
    cfg = _load(args)
    out = args.resume or _run_folder(cfg, args.out)
    print(f"[train] {cfg.train.episodes} episodes, backend {cfg.backend}, {cfg.env.benchmark}, writing {out}", file=sys.stderr)
    if checkpoint is not None:
        print(f"[train] resuming from {checkpoint}", file=sys.stderr)
    report = train(cfg, out, resume=checkpoint)
    print(f"report: {report}")
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from distpatrol.config.load import with_overrides
    from distpatrol.launch.evaluate import evaluate

    cfg = _load(args)
    extra = [f"env.estimator={args.estimator}"] * bool(args.estimator) + [f"env.benchmark={args.benchmark}"] * bool(args.benchmark)
    cfg = with_overrides(cfg, extra)
    methods = [m for spec in args.policy for m in spec.split(",") if m]
    out = _run_folder(cfg, args.out, "evaluate")
    summary = evaluate(cfg, methods, out, episodes=args.episodes, fleet_size=args.fleet_size)
    print((out / "summary.md").read_text())
    return 0 if summary else 1


def _cmd_simulate(args: argparse.Namespace) -> int:
    from distpatrol.launch.simulate import simulate

    cfg = _load(args)
    out = _run_folder(cfg, args.out)
    print(f"[simulate] {cfg.simulate.episodes} episodes on {cfg.env.map} ({cfg.env.benchmark}), writing {out}", file=sys.stderr)
    summary = simulate(cfg, out)
    print(
        f"score {summary['score']['mean']:.3f} ± {summary['score']['ci95']:.3f}   "
        f"coverage {summary['coverage']['mean']:.1%}   R2 {summary['r2']['mean']:.3f}   "
        f"{summary['agent_steps_per_s']:,.0f} agent-steps/s"
    )
    for name, path in summary["files"].items():
        print(f"  {name:9s} {path}")
    return 0


def _cmd_config_show(args: argparse.Namespace) -> int:
    from distpatrol.config.load import dump_config

    sys.stdout.write(dump_config(_load(args)))
    return 0


def _cmd_config_describe(args: argparse.Namespace) -> int:
    from distpatrol.config.docs import describe
    from distpatrol.config.schema import ExperimentConfig

    print(describe(ExperimentConfig))
    return 0


def _cmd_render_benchmark(args: argparse.Namespace) -> int:
    import numpy as np

    from distpatrol.maps import load_lake
    from distpatrol.viz.benchmark import benchmark_frames, render_benchmark

    lake = load_lake(args.map)
    frames = benchmark_frames(args.benchmark, lake.mask, args.seed, dynamic=args.dynamic, n_frames=args.frames, every=args.every)
    kind = "dynamic" if args.dynamic else "static"
    steps = np.arange(len(frames)) * args.every
    title = f"{args.benchmark} ({kind}), seed {args.seed}, {lake.name}"
    path = render_benchmark(frames, lake.mask, args.out, title=title, steps=steps)
    print(path)
    return 0


def _cmd_bench_env(args: argparse.Namespace) -> int:
    from distpatrol.bench.env import bench_env

    cfg = _load(args)
    result = bench_env(cfg.env, steps=args.steps, seed=cfg.run.seed)
    if not args.json:
        grid = result["paper_grid"]
        print(f"default map {result['map']}: {result['agent_steps_per_s']:,.0f} agent-steps/s ({result['step_ms']} ms/step)")
        if isinstance(grid, dict):
            print(f"authors' grid: {grid['agent_steps_per_s']:,.0f} agent-steps/s ({grid['step_ms']} ms/step)")
    print(json.dumps(result))
    return 0


def _cmd_bench_learner(args: argparse.Namespace) -> int:
    from distpatrol.bench.learner import bench_learner

    result = bench_learner(batch=args.batch, threads=args.threads, updates=args.updates, paper_updates=args.paper_updates, device=args.device)
    if not args.json:
        print(f"fast: {result['updates_per_s']} updates/s ({result['params']:,} params)")
        if "paper" in result:
            print(f"paper: {result['paper']['updates_per_s']} updates/s ({result['paper']['params']:,} params)")
    print(json.dumps(result))
    return 0


def _cmd_bench_replay(args: argparse.Namespace) -> int:
    from distpatrol.bench.replay import bench_replay

    result = bench_replay(capacity=args.capacity, batch_size=args.batch)
    print(json.dumps(result))
    return 0


def _cmd_bench_e2e(args: argparse.Namespace) -> int:
    from distpatrol.bench.e2e import bench_e2e

    result = bench_e2e(_load(args), seconds=args.seconds, warmup=args.warmup)
    if not args.json:
        print(f"{result['transitions_per_s']:,.0f} agent-transitions/s into replay, {result['updates_per_s']} updates/s", file=sys.stderr)
    print(json.dumps(result))
    return 0


def _cmd_bench_transport(args: argparse.Namespace) -> int:
    from distpatrol.bench.transport import bench_transport

    result = bench_transport(seconds=args.seconds, lakes=args.lakes, shared_memory=args.shared_memory)
    if not args.json:
        print(f"into the replay service: {result['transitions_per_s']:,.0f} agent-transitions/s "
              f"({result['messages_per_s']:,.0f} messages/s of {result['bytes_per_message']:,.0f} B)")
        print(f"raw zenoh: {result['raw_messages_per_s']:,.0f} messages/s, ratio {result['ratio_vs_raw']}")
    print(json.dumps(result))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `distpatrol` console script."""
    from distpatrol.env.fleet import FleetPlacementError
    from distpatrol.maps import MapError

    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ConfigError, MapError, FleetPlacementError) as err:
        print(f"distpatrol: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
