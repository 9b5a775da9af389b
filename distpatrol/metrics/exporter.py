"""MetricsServer: exports a role's stats() as distpatrol_* Prometheus metrics, read at scrape time."""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

from prometheus_client import CollectorRegistry, ProcessCollector, start_http_server
from prometheus_client.core import (
    CounterMetricFamily,
    GaugeMetricFamily,
    HistogramMetricFamily,
)

from distpatrol import __version__

PREFIX = "distpatrol_"


@dataclass(frozen=True)
class Metric:
    """How one stats key is exported: a counter (`_total` added), a gauge or a histogram, in base units."""

    name: str
    """Metric name after the `distpatrol_` prefix (snake_case, base units such as seconds or bytes)."""
    kind: str
    """counter, gauge, or histogram (the stats value is a distpatrol.metrics.histogram.Histogram snapshot)."""
    doc: str
    """HELP text."""


#: What every role reports; a key missing from a role's stats is simply not exported by it.
METRICS: dict[str, Metric] = {
    "env_steps": Metric("env_steps", "counter", "Vectorized environment steps taken by the worker."),
    "agent_steps": Metric("agent_steps", "counter", "Agent moves taken by the worker."),
    "episodes": Metric("episodes", "counter", "Episodes finished."),
    "messages_sent": Metric("transition_messages_sent", "counter", "Transition messages published."),
    "bytes_sent": Metric("transition_bytes_sent", "counter", "Bytes of transition messages published."),
    "weights_applied": Metric("weights_applied", "counter", "Weight versions loaded by the worker."),
    "policy_version": Metric("policy_version", "gauge", "Version of the weights acting in the worker."),
    "epsilon": Metric("epsilon", "gauge", "Mean exploration probability of the worker's lakes."),
    "credit_wait_s": Metric("worker_credit_wait_seconds", "counter", "Time the worker waited for the replay service's insert credits."),
    "size": Metric("replay_size", "gauge", "Agent-transitions held by the replay buffer."),
    "capacity": Metric("replay_capacity", "gauge", "Agent-transitions the replay buffer can hold."),
    "bytes": Metric("replay_bytes", "gauge", "Bytes allocated by the replay buffer."),
    "messages": Metric("transition_messages_received", "counter", "Valid transition messages ingested."),
    "ingested": Metric("replay_inserted", "counter", "Agent-transitions inserted into replay."),
    "gaps": Metric("transition_gaps", "counter", "Transition messages missing from the workers' sequences."),
    "evicted": Metric("replay_evicted", "counter", "Transitions overwritten or orphaned while live."),
    "samples_served": Metric("replay_samples_served", "counter", "Sample batches served to the learner."),
    "credits_published": Metric("replay_credits_published", "counter", "Insert-credit messages published to the workers."),
    "excused": Metric("replay_excused_inserts", "counter", "Agent-transitions inserted while the learner was gone, left out of samples_per_insert."),
    "learner_absences": Metric("replay_learner_absences", "counter", "Times the learner asked for no sample for replay.learner_timeout_s."),
    "not_ready": Metric("replay_sample_not_ready", "counter", "Sample requests answered with not yet."),
    "updates": Metric("learner_updates", "counter", "Q-network updates."),
    "weights_published": Metric("weights_published", "counter", "Weight versions published by the learner."),
    "loss": Metric("learner_loss", "gauge", "Mean TD loss of the last logged window."),
    "policy_lag": Metric("policy_lag_updates", "gauge", "Learner updates since the weights the workers act with, mean over workers."),
    "sample_age": Metric("sample_age_updates", "gauge", "Learner updates since the weights that produced the last batch, mean over it."),
    "replay_unreachable_s": Metric("learner_replay_unreachable_seconds", "gauge", "How long the replay service has not answered the learner's sample requests (0: it answers)."),
    "sample_wait_s": Metric("learner_sample_wait_seconds", "counter", "Time the learner waited for samples."),
    "update_seconds": Metric("learner_update_seconds", "histogram", "Duration of one learner update (gradient step, priorities and weights out)."),
    "worker_restarts": Metric("worker_restarts", "counter", "Env worker crashes the driver saw and restarted."),
    "role_restarts": Metric("role_restarts", "counter", "Replay service and learner crashes the driver saw and restarted."),
    "replay_snapshot_s": Metric("replay_snapshot_seconds", "gauge", "Duration of the last replay snapshot (copy and write)."),
    "replay_snapshot_held_s": Metric("replay_snapshot_held_seconds", "gauge", "How long the last replay snapshot held ingest and sampling."),
    "replay_snapshot_bytes": Metric("replay_snapshot_bytes", "gauge", "Bytes of the last replay snapshot's arrays."),
    "vae_updates": Metric("learner_vae_updates", "counter", "Online VAE-UNet updates (vae.online)."),
    "vae_loss": Metric("learner_vae_loss", "gauge", "Loss (Eq. 12) of the last online VAE-UNet update."),
    "vae_examples_received": Metric("learner_vae_examples_received", "counter", "VAE training examples the learner took in."),
    "vae_examples_dropped": Metric("learner_vae_examples_dropped", "counter", "VAE training examples pushed out of the learner's full buffer."),
    "vae_weights_published": Metric("learner_vae_weights_published", "counter", "VAE-UNet weight versions published by the learner."),
    "vae_examples_sent": Metric("vae_examples_sent", "counter", "VAE training examples sent by the worker."),
    "vae_weights_applied": Metric("vae_weights_applied", "counter", "VAE-UNet weight versions loaded by the worker."),
    "vae_version": Metric("vae_version", "gauge", "Version of the VAE-UNet weights: published (learner) or in use (worker)."),
    "eval_score": Metric("evaluation_score", "gauge", "Mean final score of the greedy policy at the last in-training evaluation."),
}


#: Series names the collector writes besides METRICS (the ProcessCollector adds distpatrol_process_*).
EXTRA_SERIES = (PREFIX + "build_info", PREFIX + "messages_dropped_total")


def series_names() -> set[str]:
    """Every series name StatsCollector can write: counters with `_total`, histograms as `_bucket`, `_sum`, `_count`."""
    names = set(EXTRA_SERIES)
    for metric in METRICS.values():
        base = PREFIX + metric.name
        if metric.kind == "counter":
            names.add(base + "_total")
        elif metric.kind == "histogram":
            names.update(base + suffix for suffix in ("_bucket", "_sum", "_count"))
        else:
            names.add(base)
    return names


class StatsCollector:
    """A Prometheus collector that reads `stats()` when scraped, labelled with role and id (low cardinality)."""

    def __init__(self, role: str, ident: str, stats: Callable[[], Mapping]):
        self.role, self.ident, self.stats = role, ident, stats

    def collect(self):
        """Yield build info, then one family per known stats key; `dropped` (reason -> count) becomes a labelled counter."""
        labels = ["role", "id"]
        values = self.stats()
        yield _build_info([self.role, self.ident])
        for key, metric in METRICS.items():
            value = values.get(key)
            if value is None:
                continue
            if metric.kind == "histogram":
                family = HistogramMetricFamily(PREFIX + metric.name, metric.doc, labels=labels)
                buckets = [(_bound(le), float(n)) for le, n in zip(value["le"], value["buckets"], strict=False)]
                family.add_metric([self.role, self.ident], [*buckets, ("+Inf", float(value["count"]))], float(value["sum"]))
                yield family
                continue
            family = (CounterMetricFamily if metric.kind == "counter" else GaugeMetricFamily)(
                PREFIX + metric.name, metric.doc, labels=labels
            )
            family.add_metric([self.role, self.ident], float(value))
            yield family
        dropped = values.get("dropped")
        if dropped is not None:
            family = CounterMetricFamily(PREFIX + "messages_dropped", "Messages rejected, by reason.", labels=[*labels, "reason"])
            for reason, count in sorted(dropped.items()):
                family.add_metric([self.role, self.ident, reason], float(count))
            yield family


def _build_info(values: list[str]) -> GaugeMetricFamily:
    """`distpatrol_build_info` (always 1): the package version, for joins and upgrade checks."""
    family = GaugeMetricFamily(PREFIX + "build_info", "Version of distpatrol serving these metrics; always 1.", labels=["role", "id", "version"])
    family.add_metric([*values, __version__], 1.0)
    return family


def _bound(le: float) -> str:
    """A bucket bound as Prometheus writes `le` (0.005, 1.0, 10.0)."""
    return repr(float(le))


class MetricsServer:
    """Serves one role's /metrics over HTTP; `port` is the one bound (a free one when asked for 0).

    `advertise` is the address scrapers reach it on, when that is not `host` (a wildcard bind).
    """

    def __init__(
        self, role: str, ident: str, stats: Callable[[], Mapping], *, host: str = "127.0.0.1", port: int = 0,
        advertise: str | None = None,
    ):
        self.registry = CollectorRegistry(auto_describe=False)
        self.registry.register(StatsCollector(role, ident, stats))
        ProcessCollector(namespace="distpatrol", registry=self.registry)  # CPU seconds, memory, open fds
        self.server, self.thread = start_http_server(port, addr=host, registry=self.registry)
        self.host, self.port = host, self.server.server_port
        self.advertise = advertise or host
        self.role, self.ident = role, ident

    @property
    def target(self) -> dict:
        """This endpoint as a Prometheus file_sd entry."""
        host = f"[{self.advertise}]" if ":" in self.advertise else self.advertise
        return {"targets": [f"{host}:{self.port}"], "labels": {"role": self.role, "id": self.ident}}

    def close(self) -> None:
        """Stop serving and free the port."""
        self.server.shutdown()
        self.server.server_close()
        self.thread.join(timeout=5)


#: The run folder's list of scrape targets (a Prometheus file_sd file).
TARGETS_FILE = "prometheus_targets.json"


def write_targets(path: Path, targets: list[dict]) -> Path:
    """Write the scrape targets as a Prometheus file_sd JSON list; returns the path."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(targets, indent=1) + "\n")
    return path
