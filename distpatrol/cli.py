"""The `distpatrol` command line: simulate, config, render and bench subcommands."""

from __future__ import annotations

import argparse
import json
import sys
from datetime import datetime
from pathlib import Path

from distpatrol.errors import InputError

#: The ground truths a --benchmark takes, in every command (the keys of importance.missions.BENCHMARKS).
BENCHMARK_NAMES = ("shekel", "algae_bloom", "algae_bloom_dynamic")
OVERRIDES_HELP = "dotted KEY=VALUE overrides, e.g. env.n_agents=6 env.benchmark=algae_bloom (see `distpatrol config describe`)"


class _DefaultsOnce(argparse.ArgumentDefaultsHelpFormatter):
    """Appends each option's default to its help, unless the help already says what it is."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        return text if "(default" in text else super()._get_help_string(action)


def _formatter(prog: str) -> argparse.HelpFormatter:
    return _DefaultsOnce(prog, max_help_position=32)


def _version() -> str:
    """The installed package's version."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("distpatrol")
    except PackageNotFoundError:
        return "unknown (not installed)"


def _add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, default=None, help="YAML config file (e.g. configs/local.yaml); none means the defaults")
    p.add_argument("overrides", nargs="*", default=[], help=OVERRIDES_HELP)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand, one builder per command group."""
    parser = argparse.ArgumentParser(
        prog="distpatrol",
        description="Distributed actor-learner training and simulation for lake-patrolling ASV fleets.",
        formatter_class=_formatter,
    )
    parser.add_argument("--version", action="version", version=f"distpatrol {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (_add_train, _add_evaluate, _add_reproduce, _add_simulate, _add_config, _add_render, _add_models, _add_vae,
                _add_bench, _add_chaos):
        add(sub)
    return parser


def _command(sub, name: str, help: str, func=None) -> argparse.ArgumentParser:
    """A subcommand `name` with the shared help formatter, run by `func` (None: a group of subcommands)."""
    p = sub.add_parser(name, help=help, formatter_class=_formatter)
    if func is not None:
        p.set_defaults(func=func)
    return p


def _add_json(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print only the JSON object")


def _add_train(sub) -> None:
    train = _command(sub, "train", "train the shared DQN fleet policy (backend local or ray)", _cmd_train)
    _add_config_args(train)
    train.add_argument("-o", "--out", type=Path, default=None, help="run folder (default: <run.out_dir>/<run.name>/<timestamp>)")
    train.add_argument("--resume", type=Path, default=None, metavar="RUN_DIR", help="continue the run in RUN_DIR from its newest checkpoint (its config.yaml, then --config and overrides)")


def _add_evaluate(sub) -> None:
    ev = _command(sub, "evaluate", "paired evaluation of policies and planners (Tables 8-9, Figs. 10-14)", _cmd_evaluate)
    _add_config_args(ev)
    ev.add_argument("--policy", action="append", required=True, help="checkpoint|run folder|pretrained:NAME|greedy|vrp|lawnmower|nrpp|random; repeat or comma-separate to compare")
    ev.add_argument("--estimator", default=None, help="importance estimator (overrides env.estimator; None: the one a pretrained policy trained with, else the config's)")
    ev.add_argument("--benchmark", default=None, choices=BENCHMARK_NAMES, help="ground truth (overrides env.benchmark and env.dynamic)")
    ev.add_argument("--episodes", type=int, default=None, help="episodes per method (default: evaluate.episodes)")
    ev.add_argument("--fleet-size", type=int, default=None, help="evaluate with this many agents (the policy may have trained with another)")
    ev.add_argument("-o", "--out", type=Path, default=None, help="output folder (default: <run.out_dir>/evaluate/<timestamp>)")


def _add_reproduce(sub) -> None:
    rp = _command(sub, "reproduce", "one of the paper's tables or figures from the shipped weights, beside the paper's values (last line: JSON with --json)", _cmd_reproduce)
    rp.add_argument("name", choices=("table4", "table5", "table6", "table8", "table9", "fig13", "fleet"),
                    help="table4-6: the importance models' RMSE (static algae, WQP, dynamic algae); table8-9: the ablation on WQP and on the static algae bloom; fig13: both ablations' missions and how soon each converges; fleet: DRL + VAE against Greedy + VAE at 2 to 8 agents")
    rp.add_argument("--config", type=Path, default=None, help="YAML config file; none means the defaults (episodes: evaluate.episodes)")
    rp.add_argument("--quick", action="store_true", help="16 paired episodes instead of evaluate.episodes (a minute or two)")
    rp.add_argument("--train", action="store_true", help="retrain every model it uses first, by the command recorded in each model's info, under <out>/train (hours), and evaluate those")
    rp.add_argument("--json", action="store_true", help="print the figures as one JSON object on the last line")
    rp.add_argument("-o", "--out", type=Path, default=None, help="output folder (default: <run.out_dir>/reproduce/<timestamp>)")
    rp.add_argument("overrides", nargs="*", default=[], help=OVERRIDES_HELP)


def _add_simulate(sub) -> None:
    sim = _command(sub, "simulate", "run episodes with a random safe fleet and draw them", _cmd_simulate)
    _add_config_args(sim)
    sim.add_argument("-o", "--out", type=Path, default=None, help="output folder (default: <run.out_dir>/<run.name>/<timestamp>)")


def _add_config(sub) -> None:
    actions = _command(sub, "config", "inspect configurations").add_subparsers(dest="config_command", required=True, metavar="ACTION")
    _add_config_args(_command(actions, "show", "print the resolved config as YAML", _cmd_config_show))
    _command(actions, "describe", "list every key with its type, default and meaning", _cmd_config_describe)


def _add_render(sub) -> None:
    what = _command(sub, "render", "draw pictures").add_subparsers(dest="render_command", required=True, metavar="WHAT")
    re_ = _command(what, "episode", "one episode of a policy or planner as an animated GIF", _cmd_render_episode)
    _add_config_args(re_)
    re_.add_argument("--policy", required=True, help="one method as evaluate takes it: checkpoint|run folder|pretrained:NAME|greedy|vrp|lawnmower|nrpp|random")
    re_.add_argument("--estimator", default=None, help="importance estimator (None: the one a pretrained policy trained with, else the config's)")
    re_.add_argument("--benchmark", default=None, choices=BENCHMARK_NAMES, help="ground truth (None keeps the config's)")
    re_.add_argument("--seed", type=int, default=0, help="episode seed (evaluate's episode i has seed evaluate.seed + i)")
    re_.add_argument("--fps", type=float, default=10.0, help="frames per second")
    re_.add_argument("-o", "--out", type=Path, default=Path("episode.gif"), help="GIF to write")
    rb = _command(what, "benchmark", "draw a ground-truth field (a strip of frames when dynamic)", _cmd_render_benchmark)
    rb.add_argument("--benchmark", choices=("shekel", "algae_bloom"), default="algae_bloom", help="ground truth")
    rb.add_argument("--seed", type=int, default=0, help="episode seed")
    rb.add_argument("--map", default="ypacarai_south", help="lake map name or path")
    rb.add_argument("--dynamic", action="store_true", help="draw the evolving field as a strip of frames")
    rb.add_argument("--frames", type=int, default=6, help="frames in a dynamic strip")
    rb.add_argument("--every", type=int, default=40, help="env steps between dynamic frames")
    rb.add_argument("-o", "--out", type=Path, default=Path("benchmark.png"), help="PNG to write")


def _add_models(sub) -> None:
    actions = _command(sub, "models", "importance models (paper §5.2)").add_subparsers(dest="models_command", required=True, metavar="ACTION")
    ms = _command(actions, "ship", "seal a trained policy or VAE-UNet into the package as pretrained:NAME", _cmd_models_ship)
    ms.add_argument("name", help="the model's name (pretrained:NAME)")
    ms.add_argument("source", type=Path, help="a run or checkpoint folder (--kind policy) or a vae.safetensors (--kind vae)")
    ms.add_argument("--kind", choices=("policy", "vae"), required=True, help="what SOURCE holds")
    ms.add_argument("--config", type=Path, required=True, help="the config.yaml it trained with")
    ms.add_argument("--command", required=True, help="the exact command that trained it")
    ms.add_argument("--commit", required=True, help="the commit of the code that trained it")
    ms.add_argument("--summary", type=Path, default=None, help="its figures: an evaluate summary.json (a policy) or a models compare one (a VAE-UNet)")
    mc = _command(actions, "compare", "paired RMSE / weighted RMSE of the models on the same NRPP missions (Fig. 7, Tables 4-6, Fig. 8)", _cmd_models_compare)
    _add_config_args(mc)
    mc.add_argument("--benchmark", default=None, choices=BENCHMARK_NAMES, help="ground truth; None keeps the config's")
    mc.add_argument("--episodes", type=int, default=100, help="paired missions")
    mc.add_argument("--models", default="myopic,rknn,gp,vae_unet", help="comma-separated estimators")
    mc.add_argument("--vae", type=Path, default=None, help="VAE-UNet weights file; without it vae_unet is skipped")
    mc.add_argument("--map", default=None, help="lake map name or path, or random:<seed>:<H>x<W>; None keeps env.map")
    mc.add_argument("--steps", type=int, default=None, help="cap each mission at this many steps; None = the distance budget")
    mc.add_argument("--gp-every", type=int, default=1, help="refit the GP every K steps and at the 33/66/100 %% steps")
    mc.add_argument("--batch", type=int, default=None, help="missions flown together; None = env.batch")
    mc.add_argument("--seed", type=int, default=None, help="episode i uses seed + i; None = evaluate.seed")
    mc.add_argument("--weight-floor", type=float, default=0.1, help="weighted RMSE weights clip(omega1, floor, 1)")
    mc.add_argument("-o", "--out", type=Path, default=None, help="output folder; None = <run.out_dir>/models/<timestamp>")


def _add_vae(sub) -> None:
    actions = _command(sub, "vae", "the VAE-UNet importance model: dataset, training, tuning (paper §4.7, §5.2)").add_subparsers(
        dest="vae_command", required=True, metavar="ACTION"
    )
    vd = _command(actions, "dataset", "ground truths paired with NRPP missions, as VAE inputs (resumable)", _cmd_vae_dataset)
    _add_config_args(vd)
    vd.add_argument("--benchmark", default=None, choices=BENCHMARK_NAMES, help="ground truth; None = env.benchmark (and env.dynamic)")
    vd.add_argument("--train", type=int, default=3000, help="training ground truths")
    vd.add_argument("--val", type=int, default=100, help="validation ground truths")
    vd.add_argument("--test", type=int, default=100, help="test ground truths")
    vd.add_argument("--chunk", type=int, default=50, help="ground truths per chunk file and per vectorized env")
    vd.add_argument("--workers", type=int, default=None, help="processes; None = min(2, CPUs)")
    vd.add_argument("-o", "--out", type=Path, required=True, help="dataset folder (re-running the same command finishes it)")
    vt = _command(actions, "train", "train a VAE-UNet on a dataset folder (resumable)", _cmd_vae_train)
    _add_config_args(vt)
    vt.add_argument("--data", type=Path, required=True, help="dataset folder of `distpatrol vae dataset`")
    vt.add_argument("--epochs", type=int, default=None, help="epochs in all; None = vae.epochs")
    vt.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"), help="torch device")
    vt.add_argument("--init", type=Path, default=None,
                    help="VAE-UNet weights to start from (e.g. another lake's vae.safetensors); None = random")
    vt.add_argument("-o", "--out", type=Path, default=None, help="run folder; an existing run is continued (default: <run.out_dir>/vae/<timestamp>)")
    vu = _command(actions, "tune", "TPE search of lr and the loss weights on validation MSE (needs the tune extra)", _cmd_vae_tune)
    _add_config_args(vu)
    vu.add_argument("--data", type=Path, required=True, help="dataset folder of `distpatrol vae dataset`")
    vu.add_argument("--trials", type=int, default=30, help="optuna trials")
    vu.add_argument("--epochs", type=int, default=3, help="epochs per trial")
    vu.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"), help="torch device")
    vu.add_argument("-o", "--out", type=Path, default=None, help="output folder (default: <run.out_dir>/vae_tune/<timestamp>)")


def _add_bench(sub) -> None:
    targets = _command(sub, "bench", "throughput benchmarks (last line: one JSON object)").add_subparsers(
        dest="bench_command", required=True, metavar="TARGET"
    )
    be = _command(targets, "env", "VecPatrolEnv agent-steps/s with a random safe fleet", _cmd_bench_env)
    _add_config_args(be)
    be.add_argument("--steps", type=int, default=1500, help="vectorized steps to time")
    _add_json(be)
    bc = _command(targets, "consensus", "closest approach of every pair of boats during each move, and stays, per policy", _cmd_bench_consensus)
    _add_config_args(bc)
    bc.add_argument("--policy", default="random,greedy,vrp,nrpp,lawnmower", help="comma-separated methods: random, planners, checkpoints")
    bc.add_argument("--steps", type=int, default=1100, help="vectorized steps per policy (env.batch lakes each)")
    _add_json(bc)
    bl = _command(targets, "learner", "double-DQN updates/s of the fast and paper presets", _cmd_bench_learner)
    bl.add_argument("--batch", type=int, default=64, help="transitions per update")
    bl.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    bl.add_argument("--updates", type=int, default=200, help="timed updates of the fast preset")
    bl.add_argument("--paper-updates", type=int, default=5, help="timed updates of the paper preset (0 skips it)")
    bl.add_argument("--device", default="cpu", choices=("cpu", "cuda", "auto"), help="torch device")
    _add_json(bl)
    br = _command(targets, "replay", "prioritized replay inserts/s and sample+update batches/s against a peer", _cmd_bench_replay)
    br.add_argument("--capacity", type=int, default=200_000, help="transitions held")
    br.add_argument("--batch", type=int, default=64, help="sample batch size")
    _add_json(br)
    bt = _command(targets, "transport", "agent-transitions/s over Zenoh into the replay service, against raw Zenoh", _cmd_bench_transport)
    bt.add_argument("--seconds", type=float, default=4.0, help="publishing time of each phase")
    bt.add_argument("--rounds", type=int, default=4, help="turns each phase takes, seconds / rounds each")
    bt.add_argument("--lakes", type=int, default=16, help="lakes per StepBatch")
    bt.add_argument("--shared-memory", action="store_true", help="let Zenoh move messages through same-host shared memory instead of TCP")
    _add_json(bt)
    bx = _command(targets, "e2e", "the whole system on an embedded Ray: env, transport, replay and learner rates", _cmd_bench_e2e)
    _add_config_args(bx)
    bx.add_argument("--seconds", type=float, default=120.0, help="measured seconds (after the warm-up)")
    bx.add_argument("--warmup", type=float, default=15.0, help="seconds before measuring")
    _add_json(bx)
    bm = _command(targets, "models", "ms per model update at M samples, VAE inference maps/s", _cmd_bench_models)
    _add_config_args(bm)
    bm.add_argument("--samples", default="100,400,800", help="comma-separated sample counts M")
    bm.add_argument("--missions", type=int, default=3, help="NRPP missions timed per model and M (median)")
    bm.add_argument("--vae", type=Path, default=None, help="VAE-UNet weights; None = an untrained VAEUNet of vae.width")
    bm.add_argument("--threads", type=int, default=1, help="torch and BLAS threads of the per-model timings")
    bm.add_argument("--seconds", type=float, default=1.0, help="timing of each VAE maps/s figure")
    _add_json(bm)
    bf = _command(targets, "floor", "the VAE-UNet's error on a static algae dataset against the oracle that knows each lake's parameters", _cmd_bench_floor)
    bf.add_argument("--data", type=Path, required=True, help="static algae_bloom dataset folder of `distpatrol vae dataset` (its test split)")
    bf.add_argument("--vae", type=Path, required=True, help="VAE-UNet weights (vae.safetensors)")
    bf.add_argument("--step", type=int, default=30, help="fleet step of the snapshot scored (one of the dataset's)")
    bf.add_argument("--draws", type=int, default=32, help="re-runs of each lake averaged by the oracle")
    bf.add_argument("--seed", type=int, default=0, help="seed of the oracle's re-runs and the VAE's prior draws")
    _add_json(bf)


def _add_chaos(sub) -> None:
    scenarios = _command(sub, "chaos", "fault and attack scenarios against the real roles (last line: one JSON object)").add_subparsers(
        dest="chaos_command", required=True, metavar="SCENARIO"
    )

    def scenario(name: str, help: str, run, config: bool = True, **defaults) -> argparse.ArgumentParser:
        p = _command(scenarios, name, help, _cmd_chaos)
        p.set_defaults(scenario=run, **defaults)
        if config:
            _add_config_args(p)
        return p

    ch = scenario("hostile", "a flood of hostile messages mixed with valid traffic into the replay service", _chaos_hostile, config=False)
    ch.add_argument("--hostile", type=int, default=100_000, help="hostile messages (every kind in turn)")
    ch.add_argument("--valid", type=int, default=100_000, help="valid StepBatches in each phase (clean, mixed with the hostile ones, mixed with as many empty messages)")
    ch.add_argument("--lakes", type=int, default=16, help="lakes per StepBatch")
    _add_json(ch)
    ck = scenario("worker-kill", "SIGKILL an env worker every period during a Ray run, against a fault-free run", _chaos_worker_kill)
    ck.add_argument("--minutes", type=float, default=10.0, help="timed minutes of each run")
    ck.add_argument("--period", type=float, default=60.0, help="seconds between kills")
    ck.add_argument("--warm-up", type=float, default=30.0, help="seconds before the timed window (and the first kill period)")
    ck.add_argument("-o", "--out", type=Path, default=None, help="folder of the two runs (default: runs/chaos-worker-kill/<time>)")
    _add_json(ck)
    cc = scenario("slow-consumer", "slow the replay service's ingest mid-run and watch the workers wait and recover", _chaos_slow_consumer)
    cc.add_argument("--warm-up", type=float, default=60.0, help="seconds before the throttle")
    cc.add_argument("--throttle", type=float, default=60.0, help="seconds the replay service is slowed")
    cc.add_argument("--after", type=float, default=60.0, help="seconds watched after the throttle")
    cc.add_argument("--delay", type=float, default=0.1, help="seconds each ingest sleeps while throttled")
    cc.add_argument("-o", "--out", type=Path, default=None, help="run folder (default: runs/chaos-slow-consumer/<time>)")
    _add_json(cc)
    for role, what in (("replay", "the replay service: restart, refill from its snapshot, count the loss"),
                       ("learner", "the learner: restart from its last checkpoint while the workers go on")):
        cr = scenario(f"{role}-kill", f"SIGKILL {what}", _chaos_role_kill, role=role)
        cr.add_argument("--kill-at", type=float, default=90.0, help="seconds into the run of the kill")
        cr.add_argument("--after", type=float, default=60.0, help="seconds the run goes on after the kill")
        cr.add_argument("--snapshot-every", type=float, default=30.0, help="seconds between replay snapshots")
        cr.add_argument("--trials", type=int, default=1, help="runs, each killed once (their figures and the worst of each)")
        cr.add_argument("--jitter", type=float, default=0.0, help="each trial kills at --kill-at plus up to this many seconds (uniform)")
        cr.add_argument("--seed", type=int, default=0, help="seed of the trials' kill times")
        cr.add_argument("-o", "--out", type=Path, default=None, help=f"run folder (default: runs/chaos-{role}-kill/<time>)")
        _add_json(cr)
    cs = scenario("soak", "a long Ray run: each role's RSS, threads, open files and metric series", _chaos_soak)
    cs.add_argument("--minutes", type=float, default=30.0, help="length of the run")
    cs.add_argument("--every", type=float, default=30.0, help="seconds between two polls of the processes")
    cs.add_argument("-o", "--out", type=Path, default=None, help="run folder (default: runs/chaos-soak/<time>)")
    _add_json(cs)


def _load(args: argparse.Namespace, first: list[str] = ()):
    """The config file with `first`, then the command line's overrides (which win)."""
    from distpatrol.config.load import load_config
    from distpatrol.config.schema import ExperimentConfig

    return load_config(ExperimentConfig, args.config, [*first, *args.overrides])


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
    if args.resume is None and any((out / name).exists() for name in ("config.yaml", "checkpoints", "train_log.json")):
        print(f"distpatrol: error: -o {out} already holds a run: continue it with --resume {out}, or pick another folder",
              file=sys.stderr)
        return 2
    print(f"[train] {cfg.train.episodes} episodes, backend {cfg.backend}, {cfg.env.benchmark}, writing {out}", file=sys.stderr)
    if checkpoint is not None:
        print(f"[train] resuming from {checkpoint}", file=sys.stderr)
    report = train(cfg, out, resume=checkpoint)
    print(f"report: {report}")
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from distpatrol.launch.evaluate import evaluate

    methods = [m for spec in args.policy for m in spec.split(",") if m]
    cfg = _method_config(args, methods)
    out = _run_folder(cfg, args.out, "evaluate")
    summary = evaluate(cfg, methods, out, episodes=args.episodes, fleet_size=args.fleet_size)
    print((out / "summary.md").read_text())
    return 0 if summary else 1


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from distpatrol.launch.reproduce import reproduce

    cfg = _load(args)
    out = _run_folder(cfg, args.out, "reproduce")
    figures = reproduce(args.name, cfg, out, quick=args.quick, train=args.train)
    print((out / f"{args.name}.md").read_text())
    if args.json:
        print(json.dumps(figures))
    return 0


def _method_config(args: argparse.Namespace, methods: list[str]):
    """The config with --estimator (else the one the shipped policies among `methods` trained with) and --benchmark;
    the coverage model they trained with unless an override sets env.coverage."""
    from distpatrol.config.load import with_overrides
    from distpatrol.importance.missions import BENCHMARKS
    from distpatrol.launch.evaluate import trained_coverage, trained_estimator

    extra = [f"env.estimator={args.estimator}"] if args.estimator else trained_estimator(methods)
    if args.benchmark:
        name, dynamic = BENCHMARKS[args.benchmark]
        extra += [f"env.benchmark={name}", f"env.dynamic={str(dynamic).lower()}"]
    return with_overrides(_load(args, first=trained_coverage(methods)), extra)


def _cmd_models_ship(args: argparse.Namespace) -> int:
    from distpatrol.launch.ship import ship_model

    folder = ship_model(args.name, args.kind, args.source, config=args.config, command=args.command, commit=args.commit,
                        summary=args.summary)
    print(f"pretrained:{args.name}: {folder}")
    return 0


def _cmd_render_episode(args: argparse.Namespace) -> int:
    from distpatrol.launch.episode_video import record_episode

    cfg = _method_config(args, [args.policy])
    result = record_episode(cfg, args.policy, args.out, seed=args.seed, fps=args.fps)
    print(f"{result['frames']} frames of {args.policy} (episode seed {args.seed}, final score {result['score']:.3f}): {result['file']}")
    return 0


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


def _cmd_bench_consensus(args: argparse.Namespace) -> int:
    from distpatrol.bench.consensus import bench_consensus

    cfg = _load(args)
    result = bench_consensus(cfg, [m for m in args.policy.split(",") if m], steps=args.steps)
    if not args.json:
        rule = "whole moves" if result["whole_move"] else "landings only"
        print(f"safe consensus over {rule}, d_safe {result['d_safe']}:")
        for spec, r in result["policies"].items():
            print(f"  {spec}: {r['closer_than_d_safe']} of {r['pair_moves']:,} pair-moves closer than d_safe, "
                  f"closest {r['closest_cells']} cells, {r['stays_per_1000_agent_steps']} stays per 1,000 agent-steps")
    print(json.dumps(result))
    return 0


def _cmd_bench_learner(args: argparse.Namespace) -> int:
    from distpatrol.bench.learner import bench_learner

    result = bench_learner(batch=args.batch, threads=args.threads, updates=args.updates, paper_updates=args.paper_updates, device=args.device)
    if not args.json:
        print(f"fast: {result['updates_per_s']} updates/s ({result['params']:,} params)")
        print(f"fast on window planes (any lake): {result['window']['updates_per_s']} updates/s ({result['window']['params']:,} params)")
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

    result = bench_transport(seconds=args.seconds, rounds=args.rounds, lakes=args.lakes, shared_memory=args.shared_memory)
    if not args.json:
        print(f"into the replay service: {result['transitions_per_s']:,.0f} agent-transitions/s "
              f"({result['messages_per_s']:,.0f} messages/s of {result['bytes_per_message']:,.0f} B)")
        print(f"raw zenoh: {result['raw_messages_per_s']:,.0f} messages/s, ratio {result['ratio_vs_raw']}")
    print(json.dumps(result))
    return 0


def _cmd_chaos(args: argparse.Namespace) -> int:
    """A chaos scenario (args.scenario): its summary unless --json, then its JSON object; exit status 0 when it passed."""
    result, passed, summary = args.scenario(args)
    if not args.json:
        for line in summary():
            print(line)
    print(json.dumps(result))
    return 0 if passed else 1


def _ray_chaos_run(args: argparse.Namespace, scenario: str):
    """(config, run folder) of a chaos scenario on backend ray (InputError when the config is not)."""
    cfg = _load(args)
    if cfg.backend != "ray":
        raise InputError(f"chaos {scenario} needs backend: ray (it kills or watches the roles' own processes)")
    return cfg, _run_folder(cfg, args.out, f"chaos-{scenario}")


def _chaos_hostile(args: argparse.Namespace):
    from distpatrol.chaos.hostile import chaos_hostile

    r = chaos_hostile(hostile=args.hostile, valid=args.valid, lakes=args.lakes)
    return r, r["all_rejected_and_counted"] and not r["crashes"] and r["only_valid_items_in_buffer"], lambda: [
        f"{r['rejected']:,} of {r['hostile_messages']:,} hostile messages rejected and counted, "
        f"{r['crashes']} crashes; valid ingest at {r['valid_rate_ratio']:.0%} of the clean rate "
        f"({r['floor_rate_ratio']:.0%} with empty messages instead); RSS +{r['rss_growth_mib']} MiB"
    ]


def _chaos_worker_kill(args: argparse.Namespace):
    from distpatrol.chaos.worker_kill import chaos_worker_kill

    r = chaos_worker_kill(*_ray_chaos_run(args, "worker-kill"), minutes=args.minutes, period_s=args.period, warm_up_s=args.warm_up)
    return r, r["all_recovered"], lambda: [
        f"{r['kills']} kills, recovered in {r['recovery_s']} s; throughput {r['throughput_ratio']:.0%} of the fault-free "
        f"run; the learner's longest pause {r['learner_longest_pause_s']['with_kills']} s"
    ]


def _chaos_slow_consumer(args: argparse.Namespace):
    from distpatrol.chaos.slow_consumer import chaos_slow_consumer

    r = chaos_slow_consumer(
        *_ray_chaos_run(args, "slow-consumer"), warm_up_s=args.warm_up, throttle_s=args.throttle, after_s=args.after,
        delay_s=args.delay,
    )
    rates = r["ingest_per_s"]
    return r, r["recovered"] and not r["dropped_since_throttle"] and not r["gaps_since_throttle"], lambda: [
        f"ingest {rates['before']:,} -> {rates['throttled']:,} -> {rates['after']:,} transitions/s; back to 90 % in "
        f"{r['recovery_s']} s; dropped {r['dropped_since_throttle'] or 'nothing'}, {r['gaps_since_throttle']} gaps; "
        f"RSS growth {r['rss_growth_mib']} MiB"
    ]


def _chaos_role_kill(args: argparse.Namespace):
    from distpatrol.chaos.role_kill import chaos_role_kill, chaos_role_kill_trials

    cfg, out = _ray_chaos_run(args, f"{args.role}-kill")
    scenario = {"role": args.role, "after_s": args.after, "snapshot_every_s": args.snapshot_every}
    if args.trials > 1 or args.jitter:
        r = chaos_role_kill_trials(cfg, out, trials=args.trials, kill_at_s=args.kill_at, jitter_s=args.jitter, seed=args.seed, **scenario)
        return r, r["passed"] == r["trials"], lambda: [
            f"{args.role} killed in {r['trials']} runs: {r['passed']} passed; worst times {r['worst']}; "
            f"{r['messages_lost']} messages lost, {r['duplicates']} duplicates"
        ]
    r = chaos_role_kill(cfg, out, kill_at_s=args.kill_at, **scenario)
    return r, r["passed"], lambda: [
        f"{args.role} killed: noticed in {r['detected_s']} s, back in {r['back_s']} s, the learner trained again "
        f"{r['learner_resumed_s']} s later, workers on new weights {r['workers_on_new_weights_s']} s later; "
        f"{r['messages_lost']} messages lost, accounted exactly: {r['accounted_exactly']}"
    ]


def _chaos_soak(args: argparse.Namespace):
    from distpatrol.chaos.soak import chaos_soak

    r = chaos_soak(*_ray_chaos_run(args, "soak"), minutes=args.minutes, every_s=args.every)
    return r, r["rss_flat"] and r["threads_and_fds_not_growing"] and r["series_bounded"], lambda: [
        f"{role}: RSS {v['rss_mib_when_full']} -> {v['rss_mib_at_end']} MiB ({v['rss_growth']:+.1%}), "
        f"threads {v['threads']}, open files {v['fds']}, series {v['max_series']}"
        for role, v in r["roles"].items()
    ]


def _cmd_models_compare(args: argparse.Namespace) -> int:
    from distpatrol.importance.compare_run import benchmark_config, compare_models

    cfg = benchmark_config(_load(args), args.benchmark, args.map)
    out = _run_folder(cfg, args.out, "models")
    try:
        compare_models(
            cfg, out, models=[m for m in args.models.split(",") if m], episodes=args.episodes, seed=args.seed,
            batch=args.batch, steps=args.steps, gp_every=args.gp_every, vae=args.vae, floor=args.weight_floor,
        )
    except (ValueError, FileNotFoundError) as err:
        print(f"distpatrol: error: {err}", file=sys.stderr)
        return 2
    print((out / "tables.md").read_text())
    print(f"written to {out}")
    return 0


def _cmd_bench_floor(args: argparse.Namespace) -> int:
    from distpatrol.bench.floor import bench_floor

    try:
        result = bench_floor(args.data, args.vae, step=args.step, draws=args.draws, seed=args.seed, progress=not args.json)
    except (ValueError, FileNotFoundError) as err:
        print(f"distpatrol: error: {err}", file=sys.stderr)
        return 2
    if not args.json:
        print(f"RMSE at step {result['step']}: VAE-UNet {result['rmse']['vae_unet']:.4f}, oracle {result['rmse']['oracle']:.4f}", file=sys.stderr)
        for band in result["bands"]:
            to = "inf" if band["to"] is None else band["to"]
            mse = "  ".join(f"{name} {v:.5f}" if v is not None else f"{name} -" for name, v in band["mse"].items())
            print(f"  distance [{band['from']}, {to}) {band['cells_per_lake']:7.1f} cells/lake  MSE {mse}", file=sys.stderr)
    print(json.dumps(result))
    return 0


def _cmd_bench_models(args: argparse.Namespace) -> int:
    from distpatrol.bench.models import bench_models

    result = bench_models(
        _load(args), samples=[int(m) for m in args.samples.split(",") if m], missions=args.missions, vae=args.vae,
        threads=args.threads, seconds=args.seconds,
    )
    if not args.json:
        for name, by_m in result["ms_per_update"].items():
            print(f"{name:8s} " + "  ".join(f"M={m}: {ms:.3f} ms" for m, ms in by_m.items()), file=sys.stderr)
        print(f"VAE ({result['vae_weights']}) maps/s: {result['vae_maps_per_s']}; GP/VAE at M={result['speedup_samples']}: "
              f"{result['vae_vs_gp_speedup']}x", file=sys.stderr)
    print(json.dumps(result))
    return 0


def _cmd_vae_dataset(args: argparse.Namespace) -> int:
    from distpatrol.importance.dataset import DatasetError, DatasetSpec, build_dataset
    from distpatrol.importance.missions import benchmark_of
    from distpatrol.launch.progress import Progress

    cfg = _load(args)
    benchmark = args.benchmark or benchmark_of(cfg.env)
    try:
        spec = DatasetSpec.from_config(cfg, benchmark, {"train": args.train, "val": args.val, "test": args.test}, chunk=args.chunk)
        manifest = build_dataset(spec, args.out, workers=args.workers, make_progress=Progress)
    except DatasetError as err:
        print(f"distpatrol: error: {err}", file=sys.stderr)
        return 2
    counts = {s: manifest["splits"][s]["count"] for s in manifest["splits"]}
    print(f"{benchmark} on {manifest['map']['name']} {manifest['map']['shape']}: {counts} ground truths x "
          f"{len(manifest['snapshot_steps'])} snapshots in {args.out}")
    return 0


def _cmd_vae_train(args: argparse.Namespace) -> int:
    from distpatrol.importance.dataset import DatasetError
    from distpatrol.importance.vae_train import TrainingError, train_vae
    from distpatrol.launch.progress import Progress

    cfg = _load(args)
    out = _run_folder(cfg, args.out, "vae")
    print(f"[vae train] {args.data} -> {out}", file=sys.stderr)
    try:
        result = train_vae(cfg, args.data, out, epochs=args.epochs, device=args.device, init=args.init, make_progress=Progress,
                           log=lambda line: print(line, file=sys.stderr, flush=True))
    except (DatasetError, TrainingError) as err:
        print(f"distpatrol: error: {err}", file=sys.stderr)
        return 2
    print(json.dumps(result))
    return 0


def _cmd_vae_tune(args: argparse.Namespace) -> int:
    from distpatrol.importance.dataset import DatasetError
    from distpatrol.importance.vae_tune import tune_vae

    cfg = _load(args)
    out = _run_folder(cfg, args.out, "vae_tune")
    try:
        result = tune_vae(cfg, args.data, out, trials=args.trials, epochs=args.epochs, device=args.device,
                          log=lambda line: print(line, file=sys.stderr, flush=True))
    except (DatasetError, ImportError) as err:
        print(f"distpatrol: error: {err}", file=sys.stderr)
        return 2
    print((out / "importances.md").read_text())
    print(json.dumps(result))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `distpatrol` console script."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except InputError as err:
        print(f"distpatrol: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
