"""ops/ cannot drift from the exporter: every PromQL of the dashboard and the alerts names a series the roles export."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import yaml
from prometheus_client import CollectorRegistry, ProcessCollector

from distpatrol.metrics.exporter import series_names

OPS = Path(__file__).resolve().parents[3] / "ops"
DASHBOARD = OPS / "grafana" / "dashboards" / "distpatrol.json"

#: Series Prometheus itself writes for every target.
PROMETHEUS_SERIES = {"up", "scrape_duration_seconds", "scrape_samples_scraped"}

#: PromQL words that look like names but are not series.
KEYWORDS = {"by", "without", "on", "ignoring", "group_left", "group_right", "and", "or", "unless", "bool", "offset", "inf", "nan"}


def _known() -> set[str]:
    registry = CollectorRegistry(auto_describe=False)
    ProcessCollector(namespace="distpatrol", registry=registry)
    process = {s.name for family in registry.collect() for s in family.samples}
    return series_names() | process | PROMETHEUS_SERIES


def series_in(expr: str) -> set[str]:
    """The series names a PromQL expression selects (label matchers, ranges, groupings and calls removed)."""
    text = re.sub(r'"(?:[^"\\]|\\.)*"', '""', expr)  # strings: label values, Grafana variables
    text = re.sub(r"\{[^}]*\}", " ", text)
    text = re.sub(r"\[[^\]]*\]", " ", text)
    text = re.sub(r"\b(by|without|on|ignoring|group_left|group_right)\s*\([^)]*\)", " ", text)
    names = set()
    for match in re.finditer(r"[A-Za-z_:][A-Za-z0-9_:]*", text):
        word = match.group()
        if re.match(r"\s*\(", text[match.end():]) or word.lower() in KEYWORDS:
            continue  # a function or an aggregation, or an operator word
        if re.fullmatch(r"\d", text[match.start() - 1:match.start()] or " "):
            continue  # the tail of a number such as 1e3
        names.add(word)
    return names


def test_the_extractor_sees_names_and_skips_functions_labels_and_ranges():
    expr = 'histogram_quantile(0.9, sum by (run, le) (rate(a_bucket{run=~"$run", le!="x"}[$__rate_interval]))) / on (run) b > bool 2'
    assert series_in(expr) == {"a_bucket", "b"}
    assert series_in("up == 0") == {"up"}


def _panels(dashboard: dict) -> list[dict]:
    found = []
    for panel in dashboard["panels"]:
        found.append(panel)
        found.extend(panel.get("panels", []))  # a collapsed row holds its panels
    return found


def _dashboard_exprs() -> list[tuple[str, str]]:
    dashboard = json.loads(DASHBOARD.read_text())
    return [(p["title"], t["expr"]) for p in _panels(dashboard) for t in p.get("targets", [])]


def _alert_exprs() -> list[tuple[str, str]]:
    rules = yaml.safe_load((OPS / "prometheus" / "alerts.yml").read_text())
    return [(r["alert"], r["expr"]) for group in rules["groups"] for r in group["rules"]]


@pytest.mark.parametrize("source", [_dashboard_exprs, _alert_exprs], ids=["dashboard", "alerts"])
def test_every_query_names_only_exported_series(source):
    known = _known()
    exprs = source()
    assert exprs
    for title, expr in exprs:
        names = series_in(expr)
        assert names, f"{title}: {expr!r} selects no series"
        assert names <= known, f"{title}: {sorted(names - known)} is not exported (see METRICS in distpatrol/metrics/exporter.py)"


def test_the_dashboard_shows_what_a_run_needs():
    shown = set().union(*(series_in(expr) for _, expr in _dashboard_exprs()))
    wanted = {
        "distpatrol_env_steps_total", "distpatrol_transition_messages_sent_total", "distpatrol_replay_inserted_total",
        "distpatrol_learner_updates_total", "distpatrol_learner_update_seconds_bucket", "distpatrol_learner_loss",
        "distpatrol_epsilon", "distpatrol_evaluation_score", "distpatrol_replay_size", "distpatrol_replay_capacity",
        "distpatrol_transition_gaps_total", "distpatrol_messages_dropped_total", "distpatrol_policy_lag_updates",
        "distpatrol_worker_restarts_total", "distpatrol_process_cpu_seconds_total",
        "distpatrol_process_resident_memory_bytes",
    }
    assert wanted <= shown, sorted(wanted - shown)


def test_the_dashboard_is_provisionable_as_it_is():
    dashboard = json.loads(DASHBOARD.read_text())
    assert dashboard["uid"] and dashboard["title"] and "id" not in dashboard  # no instance-specific id
    variables = {v["name"]: v for v in dashboard["templating"]["list"]}
    assert variables["datasource"]["type"] == "datasource" and variables["datasource"]["query"] == "prometheus"
    assert "run" in variables
    ids = [p["id"] for p in _panels(dashboard)]
    assert len(ids) == len(set(ids))
    cells: dict[tuple[int, int], str] = {}
    for panel in _panels(dashboard):  # no two panels cover the same grid cell
        grid = panel["gridPos"]
        for x in range(grid["x"], grid["x"] + grid["w"]):
            for y in range(grid["y"], grid["y"] + grid["h"]):
                assert (x, y) not in cells, f"{panel['title']} overlaps {cells[(x, y)]}"
                cells[(x, y)] = panel["title"]
    for panel in _panels(dashboard):
        grid = panel["gridPos"]
        assert 0 <= grid["x"] and grid["x"] + grid["w"] <= 24 and grid["h"] > 0, panel["title"]
        if panel["type"] == "row":
            continue
        assert panel["datasource"] == {"type": "prometheus", "uid": "${datasource}"}, panel["title"]
        for target in panel["targets"]:
            assert 'run=~"$run"' in target["expr"], f"{panel['title']}: the run variable does not filter {target['expr']!r}"
    datasources = yaml.safe_load((OPS / "grafana" / "provisioning" / "datasources" / "prometheus.yml").read_text())
    providers = yaml.safe_load((OPS / "grafana" / "provisioning" / "dashboards" / "distpatrol.yml").read_text())
    assert datasources["apiVersion"] == providers["apiVersion"] == 1
    (source,) = datasources["datasources"]
    assert source["type"] == "prometheus" and source["uid"] == variables["datasource"]["current"]["value"]
    assert source["url"].startswith("http://127.0.0.1:")
    (provider,) = providers["providers"]
    assert provider["type"] == "file" and provider["options"]["path"]


def test_prometheus_scrapes_the_run_targets_files_with_the_alert_rules():
    config = yaml.safe_load((OPS / "prometheus" / "prometheus.yml").read_text())
    (job,) = config["scrape_configs"]
    assert job["honor_labels"] is True  # keep the roles' role/id labels (no exported_role)
    (sd,) = job["file_sd_configs"]
    for pattern in sd["files"]:  # Prometheus accepts a * in the last path segment only
        assert "*" not in str(Path(pattern).parent)
    for rules in config["rule_files"]:
        assert (OPS / "prometheus" / rules).is_file()
