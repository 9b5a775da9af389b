"""`distpatrol reproduce NAME`: one of the paper's tables from the shipped weights, beside the paper's values."""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TextIO

import numpy as np

from distpatrol.config.load import dump_config, with_overrides
from distpatrol.config.schema import ExperimentConfig
from distpatrol.evaluation.stats import mean_ci, paired_wilcoxon, step_curve, steps_within
from distpatrol.importance.compare_run import benchmark_config, compare_models
from distpatrol.launch.evaluate import paired_run, write_evaluation
from distpatrol.launch.retrain import retrain
from distpatrol.pretrained import PretrainedError, pretrained_info, shipped
from distpatrol.viz.evaluation import SCORE_LABEL, render_by_size, render_curves

#: Episodes of `--quick`: one batch of lakes.
QUICK_EPISODES = 16
#: The rows of Tables 8-9, in the paper's order: (policy, estimator).
ROWS = {
    "DRL + Myopic": ("drl", "myopic"),
    "DRL + VAE": ("drl", "vae_unet"),
    "Greedy + VAE": ("greedy", "vae_unet"),
    "Greedy + Myopic": ("greedy", "myopic"),
}
#: The planners of the paper's Fig. 11 and our other baselines, in Tables 8-9 beside the ablation (no values in the
#: paper's tables); each with the VAE-UNet, as the paper compares them ("all algorithms will use the VAE-UNet").
BASELINES = {"VRP + VAE": ("vrp", "vae_unet"), "NRPP + VAE": ("nrpp", "vae_unet"), "Lawnmower + VAE": ("lawnmower", "vae_unet")}
#: Every row a table can hold: (policy, estimator).
METHODS = {**ROWS, **BASELINES}


@dataclass(frozen=True)
class AblationTable:
    """Table 8 or 9 of the paper: DRL and Greedy, each with the Myopic and the VAE-UNet importance map."""

    name: str
    benchmark: str
    title: str
    policies: dict[str, str]
    """Estimator -> the shipped DRL policy trained with it."""
    vae: str
    """The shipped VAE-UNet of the benchmark."""
    paper: dict[str, tuple[float, float, float, float]]
    """Row -> the paper's score mean and 95 % CI, R² mean and 95 % CI."""
    coverage: str
    """env.coverage the DRL policies trained with and every row patrols under (the paper's tables match the authors'
    Euclidean disc, not the graph neighbourhood the paper defines)."""


TABLES = {
    "table8": AblationTable(
        "table8", "shekel", "Table 8: the ablation on the WQP (Shekel) benchmark",
        {"myopic": "pretrained:wqp-myopic", "vae_unet": "pretrained:wqp-vae"}, "pretrained:vae-wqp",
        {"DRL + Myopic": (0.484, 0.0062, 0.965, 0.0031), "DRL + VAE": (0.462, 0.0062, 0.992, 0.0008),
         "Greedy + VAE": (0.475, 0.0078, 0.992, 0.0008), "Greedy + Myopic": (0.490, 0.0096, 0.964, 0.0032)},
        "euclidean",
    ),
    "table9": AblationTable(
        "table9", "algae_bloom", "Table 9: the ablation on the static algae bloom benchmark",
        {"myopic": "pretrained:algae-myopic", "vae_unet": "pretrained:algae-vae"}, "pretrained:vae-algae",
        {"DRL + Myopic": (0.424, 0.0036, 0.818, 0.0052), "DRL + VAE": (0.401, 0.003, 0.974, 0.0002),
         "Greedy + VAE": (0.429, 0.0074, 0.983, 0.0011), "Greedy + Myopic": (0.429, 0.0074, 0.820, 0.0066)},
        "euclidean",
    ),
}


@dataclass(frozen=True)
class ErrorTable:
    """Table 4, 5 or 6 of the paper: the importance models' RMSE at 33, 66 and 100 % of NRPP missions."""

    name: str
    benchmark: str
    """A BENCHMARKS name (the dynamic algae bloom is its own)."""
    title: str
    vae: str
    paper: dict[str, tuple[float, ...]]
    """Model -> the paper's RMSE mean and 95 % CI at 33, 66 and 100 %."""


#: The models of Tables 4-6, our names.
ERROR_MODELS = ("myopic", "rknn", "gp", "vae_unet")
#: Steps of the missions of Tables 4-6 (the authors' 101-step missions, step 0 the start).
ERROR_STEPS = 100
ERROR_TABLES = {
    "table4": ErrorTable(
        "table4", "algae_bloom", "Table 4: RMSE of the importance models, static algae bloom", "pretrained:vae-algae",
        {"rknn": (.117, .012, .086, .009, .071, .008), "myopic": (.137, .012, .115, .011, .102, .011),
         "gp": (.107, .013, .078, .010, .065, .008), "vae_unet": (.077, .011, .055, .007, .047, .005)},
    ),
    "table5": ErrorTable(
        "table5", "shekel", "Table 5: RMSE of the importance models, WQP (Shekel)", "pretrained:vae-wqp",
        {"rknn": (.163, .017, .102, .012, .065, .010), "myopic": (.175, .017, .120, .012, .084, .010),
         "gp": (.056, .010, .024, .003, .015, .002), "vae_unet": (.036, .007, .017, .001, .013, .001)},
    ),
    "table6": ErrorTable(
        "table6", "algae_bloom_dynamic", "Table 6: RMSE of the importance models, dynamic algae bloom",
        "pretrained:vae-algae-dynamic",
        {"rknn": (.125, .012, .100, .009, .092, .007), "myopic": (.144, .012, .124, .011, .113, .009),
         "gp": (.115, .012, .091, .009, .087, .008), "vae_unet": (.086, .009, .072, .006, .076, .005)},
    ),
}
#: The comparisons the paper's claims rest on: (key of the JSON line, row, the row it is measured against).
MARGINS = (("drl_vae_vs_greedy_vae", "DRL + VAE", "Greedy + VAE"), ("drl_vae_vs_drl_myopic", "DRL + VAE", "DRL + Myopic"))
#: Fig. 13's comparisons of the steps to converge: (key, row, the row it is measured against).
SOONER = (("drl_vae_vs_drl_myopic", "DRL + VAE", "DRL + Myopic"), ("greedy_vae_vs_greedy_myopic", "Greedy + VAE", "Greedy + Myopic"))


#: The figures `reproduce` writes besides the tables, and the ablation tables whose models each one uses.
FIGURES = {"fig13": ("table8", "table9"), "fleet": ("table9",)}
#: Fleet sizes of `reproduce fleet`.
FLEET_SIZES = (2, 3, 4, 6, 8)
#: The rows `reproduce fleet` compares at every fleet size, on the static algae bloom (Table 9's models).
FLEET_ROWS = ("DRL + VAE", "Greedy + VAE")
#: Fig. 13: a mission has converged at the first step its score is within this fraction of its final value.
CONVERGED = 0.05
#: Fig. 13's claim: DRL + VAE converges this much sooner than DRL + Myopic (the paper's "30 % faster").
PAPER_SOONER = -0.30


def reproduce(
    name: str, cfg: ExperimentConfig, out: Path, *, quick: bool = False, train: bool = False, log: TextIO | None = None
) -> dict:
    """Table or figure `name` into `out`: `out`/NAME.md and NAME.json; returns its figures.

    Every shipped model it needs is checked before any episode runs (PretrainedError names a missing one); with
    `train` each is retrained first by its recorded command, under `out`/train, and the retrained ones are evaluated.
    """
    out = Path(out)
    cfg = with_overrides(cfg, [f"evaluate.episodes={QUICK_EPISODES if quick else cfg.evaluate.episodes}"])
    if name in ERROR_TABLES:
        table = ERROR_TABLES[name]
        _check_shipped(name, [table.vae])
        if train:
            table = replace(table, vae=retrain([table.vae], [], out / "train", log)[table.vae])
        return _reproduce_errors(table, cfg, out, log=log)
    tables = [TABLES[t] for t in FIGURES.get(name, (name,))]
    rows = FLEET_ROWS if name == "fleet" else tuple(ROWS)
    _check_shipped(name, [spec for table in tables for spec in _needed(table, rows)])
    for table in tables:
        _check_estimators(table, rows)
    if train:
        tables = [_retrained(table, rows, out / "train", log) for table in tables]
    if name == "fig13":
        return _reproduce_fig13(tables, cfg, out, log=log)
    if name == "fleet":
        return _reproduce_fleet(tables[0], cfg, out, log=log)
    return _reproduce_table(tables[0], cfg, out, log=log)


def _reproduce_table(table: AblationTable, cfg: ExperimentConfig, out: Path, *, log: TextIO | None) -> dict:
    """Table 8 or 9: the four rows and the baselines, the evaluation's files and the two margins."""
    runs, logs = _ablation(table, cfg, METHODS, log)
    out.mkdir(parents=True, exist_ok=True)
    for est, run in runs.items():
        (out / f"config_{est}.yaml").write_text(dump_config(run.cfg))
    base = next(iter(runs.values())).cfg
    summary = write_evaluation(base, {row: (_spec(table, row), METHODS[row][1]) for row in METHODS}, logs, out)
    figures = {"table": table.name, "episodes": base.evaluate.episodes,
               "scores": {row: summary["methods"][row]["score"]["mean"] for row in METHODS}}
    for key, a, b in MARGINS:
        figures[key], figures[f"{key}_p"] = _margin(logs[a].final["score"], logs[b].final["score"])
    (out / f"{table.name}.md").write_text(_markdown(table, summary, figures))
    (out / f"{table.name}.json").write_text(json.dumps(figures, indent=2) + "\n")
    return figures


def _reproduce_fig13(tables: list[AblationTable], cfg: ExperimentConfig, out: Path, *, log: TextIO | None) -> dict:
    """Fig. 13: the four rows' missions on both benchmarks, and the step at which each mission converged."""
    figures = {"table": "fig13", "episodes": cfg.evaluate.episodes, "converged_within": CONVERGED, "benchmarks": {}}
    curves, marks = {row: {} for row in ROWS}, {row: {} for row in ROWS}
    for table in tables:
        _, logs = _ablation(table, cfg, ROWS, log)
        steps = {row: steps_within(g.steps["score"], g.final["score"], CONVERGED) for row, g in logs.items()}
        got = {"steps": {row: mean_ci(s) for row, s in steps.items()}}
        for key, a, b in SOONER:
            got[key], got[f"{key}_p"] = _margin(steps[a], steps[b])
        figures["benchmarks"][table.benchmark] = got
        for row, g in logs.items():
            curves[row][table.benchmark] = step_curve(g.steps["score"])
            marks[row][table.benchmark] = got["steps"][row][0]
    out.mkdir(parents=True, exist_ok=True)
    panels = tuple((t.benchmark, f"{t.benchmark}: {SCORE_LABEL}") for t in tables)
    render_curves(out / "fig13.png", curves, panels, xlabel="step", marks=marks,
                  title=f"Fig. 13: the ablation's missions, {cfg.evaluate.episodes} paired episodes each "
                        f"(dashed: within {CONVERGED:.0%} of the final score)")
    (out / "fig13.md").write_text(_fig13_markdown(tables, figures))
    (out / "fig13.json").write_text(json.dumps(figures, indent=2) + "\n")
    return figures


def _reproduce_fleet(table: AblationTable, cfg: ExperimentConfig, out: Path, *, log: TextIO | None) -> dict:
    """DRL + VAE against Greedy + VAE on the table's benchmark at every size of FLEET_SIZES."""
    key, a, b = MARGINS[0]
    figures = {"table": "fleet", "episodes": cfg.evaluate.episodes, "sizes": list(FLEET_SIZES),
               "scores": {row: [] for row in FLEET_ROWS}, "ci95": {row: [] for row in FLEET_ROWS}, key: [], f"{key}_p": []}
    for size in FLEET_SIZES:
        _, logs = _ablation(table, with_overrides(cfg, [f"env.n_agents={size}"]), FLEET_ROWS, log)
        for row in FLEET_ROWS:
            mean, half = mean_ci(logs[row].final["score"])
            figures["scores"][row].append(mean)
            figures["ci95"][row].append(half)
        margin, p = _margin(logs[a].final["score"], logs[b].final["score"])
        figures[key].append(margin)
        figures[f"{key}_p"].append(p)
    out.mkdir(parents=True, exist_ok=True)
    render_by_size(out / "fleet.png", list(FLEET_SIZES), {row: (figures["scores"][row], figures["ci95"][row])
                   for row in FLEET_ROWS}, ylabel=f"final {SCORE_LABEL}",
                   title=f"{table.benchmark}, {cfg.evaluate.episodes} paired episodes per fleet size")
    (out / "fleet.md").write_text(_fleet_markdown(table, figures))
    (out / "fleet.json").write_text(json.dumps(figures, indent=2) + "\n")
    return figures


def _needed(table: AblationTable, rows) -> list[str]:
    """The shipped models `rows` of `table` patrol with: the DRL policies, then the VAE-UNet."""
    drl = [spec for est, spec in table.policies.items() if ("drl", est) in (METHODS[row] for row in rows)]
    return [*drl, table.vae]


def _check_estimators(table: AblationTable, rows) -> None:
    """PretrainedError when a shipped DRL policy of `rows` trained with another estimator than its row's, or under
    another coverage model than the table's."""
    for spec in _needed(table, rows)[:-1]:
        estimator = next(est for est, s in table.policies.items() if s == spec)
        info = pretrained_info(spec, "policy")
        if info["estimator"] != estimator:
            raise PretrainedError(f"{spec} trained with estimator {info['estimator']}, {table.name} takes it as its "
                                  f"{estimator} row")
        coverage = info["config"]["env"]["coverage"]
        if coverage != table.coverage:
            raise PretrainedError(f"{spec} trained with env.coverage={coverage}, {table.name} patrols with "
                                  f"env.coverage={table.coverage}")


def _retrained(table: AblationTable, rows, folder: Path, log: TextIO | None) -> AblationTable:
    """`table` with the models `rows` need retrained under `folder` (`retrain`)."""
    trained = retrain([table.vae], _needed(table, rows)[:-1], folder, log)
    return replace(table, policies={est: trained.get(spec, spec) for est, spec in table.policies.items()},
                   vae=trained[table.vae])


def _spec(table: AblationTable, row: str) -> str:
    """The method spec of `row`: the shipped DRL policy of its estimator, or the planner's name."""
    policy, estimator = METHODS[row]
    return table.policies[estimator] if policy == "drl" else policy


def _ablation(table: AblationTable, cfg: ExperimentConfig, rows, log: TextIO | None) -> tuple[dict, dict]:
    """`rows` on the table's benchmark, paired: (estimator -> its PairedRun, row -> MethodLog in the order of `rows`)."""
    base = with_overrides(cfg, [f"env.benchmark={table.benchmark}", "env.dynamic=false", f"env.coverage={table.coverage}"])
    settings = {"myopic": ["env.estimator=myopic", "env.estimator_weights=''"],
                "vae_unet": ["env.estimator=vae_unet", f"env.estimator_weights={table.vae}"]}
    runs, logs = {}, {}
    for estimator, overrides in settings.items():
        mine = [row for row in rows if METHODS[row][1] == estimator]
        if not mine:
            continue
        runs[estimator] = run = paired_run(with_overrides(base, overrides), [_spec(table, row) for row in mine])
        got = run(log)
        for label, spec in run.specs.items():
            row = next(r for r in mine if _spec(table, r) == spec)
            logs[row] = replace(got[label], method=row)
    return runs, {row: logs[row] for row in rows}


def _margin(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """mean(a) / mean(b) - 1 and the paired Wilcoxon p of a against b."""
    return float(np.mean(a) / np.mean(b) - 1.0), paired_wilcoxon(a, b)[1]


def _check_shipped(name: str, needed: list[str]) -> None:
    """PretrainedError naming every model of `needed` that is not shipped."""
    missing = [spec for spec in needed if spec.split(":", 1)[1] not in shipped()]
    if missing:
        raise PretrainedError(f"{name} needs {', '.join(missing)}, not shipped; shipped: {', '.join(shipped()) or 'none'}")


def _reproduce_errors(table: ErrorTable, cfg: ExperimentConfig, out: Path, *, log: TextIO | None) -> dict:
    """The models' RMSE on paired NRPP missions (`models compare`, the GP refit at the table's steps only)."""
    _check_shipped(table.name, [table.vae])
    cfg = with_overrides(benchmark_config(cfg, table.benchmark, None), [f"env.estimator_weights={table.vae}"])
    episodes = cfg.evaluate.episodes
    summary = compare_models(cfg, out, models=ERROR_MODELS, episodes=episodes, steps=ERROR_STEPS, gp_every=ERROR_STEPS,
                             vae=table.vae, **({"log": log} if log is not None else {}))
    rmse = {m: [summary["tables"][m]["rmse"][at][0] for at in ("p33", "p66", "p100")] for m in ERROR_MODELS}
    figures = {"table": table.name, "episodes": episodes, "rmse": rmse,
               "vae_vs_gp": [v / g - 1.0 for v, g in zip(rmse["vae_unet"], rmse["gp"])]}
    lines = [
        f"# {table.title}", "",
        f"{summary['map']}, {summary['n_agents']} NRPP agents, {episodes} paired missions of {ERROR_STEPS} steps "
        f"(seeds {summary['seeds'][0]}..{summary['seeds'][1]}), every model fed the same samples; RMSE over water, "
        "mean ± half-width of the 95 % CI (Student t). The GP refits at the table's steps only.", "",
        "| Model | 33 %, ours | paper | 66 %, ours | paper | 100 %, ours | paper |", "|---|---|---|---|---|---|---|",
    ]
    for model in ERROR_MODELS:
        cells = [f"{summary['tables'][model]['rmse'][at][0]:.4f} ± {summary['tables'][model]['rmse'][at][1]:.4f} "
                 f"| {table.paper[model][2 * i]:.3f} ± {table.paper[model][2 * i + 1]:.3f}"
                 for i, at in enumerate(("p33", "p66", "p100"))]
        lines.append(f"| {model} | " + " | ".join(cells) + " |")
    paper = [table.paper["vae_unet"][i] / table.paper["gp"][i] - 1.0 for i in (0, 2, 4)]
    lines += ["", "| VAE-UNet against the GP | 33 % | 66 % | 100 % |", "|---|---|---|---|",
              "| ours | " + " | ".join(f"{f:+.1%}" for f in figures["vae_vs_gp"]) + " |",
              "| paper (tables) | " + " | ".join(f"{f:+.1%}" for f in paper) + " |",
              "", f"VAE-UNet: `{table.vae}`. Curves: `errors.png`; every pair's test: `tables.md`, `wilcoxon.csv`."]
    (out / f"{table.name}.md").write_text("\n".join(lines) + "\n")
    (out / f"{table.name}.json").write_text(json.dumps(figures, indent=2) + "\n")
    return figures


def _markdown(table: AblationTable, summary: dict, figures: dict) -> str:
    """NAME.md: ours beside the paper's, then the two margins the paper claims and their p-values."""
    lo, hi = summary["seeds"]
    lines = [
        f"# {table.title}", "",
        f"{summary['map']}, {summary['n_agents']} agents, {summary['episodes']} paired episodes (seeds {lo}..{hi}), "
        "ε = 0; final values, mean ± half-width of the 95 % CI (Student t). Lower w×(ω0+ω1) is better.", "",
        "| Method | w×(ω0+ω1), ours | paper | R², ours | paper | spec |",
        "|---|---|---|---|---|---|",
    ]
    for row in METHODS:
        ours, paper = summary["methods"][row], table.paper.get(row)
        score, r2 = (f"{paper[0]:.3f} ± {paper[1]:.4f}", f"{paper[2]:.3f} ± {paper[3]:.4f}") if paper else ("–", "–")
        lines.append(
            f"| {row} | {ours['score']['mean']:.3f} ± {ours['score']['ci95']:.4f} | {score} "
            f"| {ours['r2']['mean']:.3f} ± {ours['r2']['ci95']:.4f} | {r2} | `{summary['specs'][row]}` |"
        )
    lines += ["", "| Claim | ours | p (Wilcoxon, paired) | paper |", "|---|---|---|---|"]
    for key, a, b in MARGINS:
        paper = table.paper[a][0] / table.paper[b][0] - 1.0
        lines.append(f"| {a} against {b} | {figures[key]:+.1%} | {figures[key + '_p']:.3g} | {paper:+.1%} |")
    lines += ["", "The mission curves (Fig. 13): `mission.png`; every pair's test: `summary.md`, `wilcoxon.csv`."]
    return "\n".join(lines) + "\n"


def _fig13_markdown(tables: tuple[AblationTable, ...], figures: dict) -> str:
    """fig13.md: each row's steps to converge on each benchmark, then the VAE's head start against the paper's."""
    lines = [
        "# Fig. 13: how soon each method's score converges", "",
        f"{figures['episodes']} paired episodes per benchmark, ε = 0. Converged: the first mission step at which an "
        f"episode's score is within {CONVERGED:.0%} of its final value; mean ± half-width of the 95 % CI over episodes.", "",
        "| Method | " + " | ".join(f"{t.benchmark}: steps" for t in tables) + " |", "|---|" + "---|" * len(tables),
    ]
    for row in ROWS:
        cells = [f"{figures['benchmarks'][t.benchmark]['steps'][row][0]:.1f} ± "
                 f"{figures['benchmarks'][t.benchmark]['steps'][row][1]:.1f}" for t in tables]
        lines.append(f"| {row} | " + " | ".join(cells) + " |")
    lines += ["", "| Claim | benchmark | ours | p (Wilcoxon, paired) | paper |", "|---|---|---|---|---|"]
    for key, a, b in SOONER:
        for t in tables:
            got = figures["benchmarks"][t.benchmark]
            paper = f"{PAPER_SOONER:+.0%}" if key == SOONER[0][0] else "-"
            lines.append(f"| {a} against {b} | {t.benchmark} | {got[key]:+.1%} | {got[key + '_p']:.3g} | {paper} |")
    lines += ["", "Negative: sooner. The curves, the dashed lines at the mean step of convergence: `fig13.png`."]
    return "\n".join(lines) + "\n"


def _fleet_markdown(table: AblationTable, figures: dict) -> str:
    """fleet.md: both rows' final scores at every fleet size, and DRL + VAE's margin."""
    key = MARGINS[0][0]
    lines = [
        "# DRL + VAE against Greedy + VAE by fleet size", "",
        f"{table.benchmark}, {figures['episodes']} paired episodes per size, ε = 0; the policy "
        f"`{table.policies['vae_unet']}` trained with 4 agents. Final w×(ω0+ω1), mean ± half-width of the 95 % CI; "
        "lower is better.", "",
        "| agents | " + " | ".join(FLEET_ROWS) + " | DRL + VAE against Greedy + VAE | p (Wilcoxon, paired) |",
        "|---|" + "---|" * (len(FLEET_ROWS) + 2),
    ]
    for i, size in enumerate(figures["sizes"]):
        cells = [f"{figures['scores'][row][i]:.3f} ± {figures['ci95'][row][i]:.4f}" for row in FLEET_ROWS]
        lines.append(f"| {size} | " + " | ".join(cells) + f" | {figures[key][i]:+.1%} | {figures[key + '_p'][i]:.3g} |")
    lines += ["", "The same as a picture: `fleet.png`."]
    return "\n".join(lines) + "\n"


