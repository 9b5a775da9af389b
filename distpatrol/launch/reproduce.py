"""`distpatrol reproduce NAME`: one of the paper's tables from the shipped weights, beside the paper's values."""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TextIO

import numpy as np

from distpatrol.config.load import dump_config, with_overrides
from distpatrol.config.schema import ExperimentConfig
from distpatrol.evaluation.stats import paired_wilcoxon
from distpatrol.importance.compare_run import benchmark_config, compare_models
from distpatrol.launch.evaluate import paired_run, write_evaluation
from distpatrol.pretrained import PretrainedError, pretrained_info, shipped

#: Episodes of `--quick`: one batch of lakes.
QUICK_EPISODES = 16
#: The rows of Tables 8-9, in the paper's order: (policy, estimator).
ROWS = {
    "DRL + Myopic": ("drl", "myopic"),
    "DRL + VAE": ("drl", "vae_unet"),
    "Greedy + VAE": ("greedy", "vae_unet"),
    "Greedy + Myopic": ("greedy", "myopic"),
}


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


TABLES = {
    "table8": AblationTable(
        "table8", "shekel", "Table 8: the ablation on the WQP (Shekel) benchmark",
        {"myopic": "pretrained:wqp-myopic", "vae_unet": "pretrained:wqp-vae"}, "pretrained:vae-wqp",
        {"DRL + Myopic": (0.484, 0.0062, 0.965, 0.0031), "DRL + VAE": (0.462, 0.0062, 0.992, 0.0008),
         "Greedy + VAE": (0.475, 0.0078, 0.992, 0.0008), "Greedy + Myopic": (0.490, 0.0096, 0.964, 0.0032)},
    ),
    "table9": AblationTable(
        "table9", "algae_bloom", "Table 9: the ablation on the static algae bloom benchmark",
        {"myopic": "pretrained:algae-myopic", "vae_unet": "pretrained:algae-vae"}, "pretrained:vae-algae",
        {"DRL + Myopic": (0.424, 0.0036, 0.818, 0.0052), "DRL + VAE": (0.401, 0.003, 0.974, 0.0002),
         "Greedy + VAE": (0.429, 0.0074, 0.983, 0.0011), "Greedy + Myopic": (0.429, 0.0074, 0.820, 0.0066)},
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


def reproduce(name: str, cfg: ExperimentConfig, out: Path, *, quick: bool = False, log: TextIO | None = None) -> dict:
    """Table `name` from the shipped models into `out`: `out`/NAME.md and NAME.json; returns its figures.

    Every shipped model the table needs is checked before any episode runs (PretrainedError names a missing one).
    """
    if name in ERROR_TABLES:
        return _reproduce_errors(ERROR_TABLES[name], cfg, Path(out), quick=quick, log=log)
    table = TABLES[name]
    _check_shipped(name, [*table.policies.values(), table.vae])
    base = with_overrides(cfg, [
        f"env.benchmark={table.benchmark}", "env.dynamic=false",
        f"evaluate.episodes={QUICK_EPISODES if quick else cfg.evaluate.episodes}",
    ])
    estimators = {
        "myopic": with_overrides(base, ["env.estimator=myopic", "env.estimator_weights=''"]),
        "vae_unet": with_overrides(base, ["env.estimator=vae_unet", f"env.estimator_weights={table.vae}"]),
    }
    for estimator, spec in table.policies.items():
        trained = pretrained_info(spec, "policy")["estimator"]
        if trained != estimator:
            raise PretrainedError(f"{spec} trained with estimator {trained}, {name} takes it as its {estimator} row")
    specs = {row: table.policies[est] if policy == "drl" else policy for row, (policy, est) in ROWS.items()}
    runs = {est: paired_run(c, [s for row, s in specs.items() if ROWS[row][1] == est]) for est, c in estimators.items()}
    logs = {}
    for est, run in runs.items():
        got = run(log)
        for label, spec in run.specs.items():
            row = next(r for r, s in specs.items() if s == spec and ROWS[r][1] == est)
            logs[row] = replace(got[label], method=row)
    logs = {row: logs[row] for row in ROWS}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for est, c in estimators.items():
        (out / f"config_{est}.yaml").write_text(dump_config(c))
    summary = write_evaluation(base, {row: (specs[row], ROWS[row][1]) for row in ROWS}, logs, out)
    figures = {"table": name, "episodes": base.evaluate.episodes,
               "scores": {row: summary["methods"][row]["score"]["mean"] for row in ROWS}}
    for key, a, b in MARGINS:
        figures[key] = float(np.mean(logs[a].final["score"]) / np.mean(logs[b].final["score"]) - 1.0)
        figures[f"{key}_p"] = paired_wilcoxon(logs[a].final["score"], logs[b].final["score"])[1]
    (out / f"{name}.md").write_text(_markdown(table, summary, figures))
    (out / f"{name}.json").write_text(json.dumps(figures, indent=2) + "\n")
    return figures


def _check_shipped(name: str, needed: list[str]) -> None:
    """PretrainedError naming every model of `needed` that is not shipped."""
    missing = [spec for spec in needed if spec.split(":", 1)[1] not in shipped()]
    if missing:
        raise PretrainedError(f"{name} needs {', '.join(missing)}, not shipped; shipped: {', '.join(shipped()) or 'none'}")


def _reproduce_errors(table: ErrorTable, cfg: ExperimentConfig, out: Path, *, quick: bool, log: TextIO | None) -> dict:
    """The models' RMSE on paired NRPP missions (`models compare`, the GP refit at the table's steps only)."""
    _check_shipped(table.name, [table.vae])
    cfg = with_overrides(benchmark_config(cfg, table.benchmark, None), [f"env.estimator_weights={table.vae}"])
    episodes = QUICK_EPISODES if quick else cfg.evaluate.episodes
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
    for row, (score, score_ci, r2, r2_ci) in table.paper.items():
        ours = summary["methods"][row]
        lines.append(
            f"| {row} | {ours['score']['mean']:.3f} ± {ours['score']['ci95']:.4f} | {score:.3f} ± {score_ci:.4f} "
            f"| {ours['r2']['mean']:.3f} ± {ours['r2']['ci95']:.4f} | {r2:.3f} ± {r2_ci:.4f} | `{summary['specs'][row]}` |"
        )
    lines += ["", "| Claim | ours | p (Wilcoxon, paired) | paper |", "|---|---|---|---|"]
    for key, a, b in MARGINS:
        paper = table.paper[a][0] / table.paper[b][0] - 1.0
        lines.append(f"| {a} against {b} | {figures[key]:+.1%} | {figures[key + '_p']:.3g} | {paper:+.1%} |")
    lines += ["", "The mission curves (Fig. 13): `mission.png`; every pair's test: `summary.md`, `wilcoxon.csv`."]
    return "\n".join(lines) + "\n"
