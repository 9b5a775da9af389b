"""backend ray on a real embedded 2-CPU Ray over real Zenoh: same results as local, a whole smoke run, clean shutdown."""

from __future__ import annotations

import io
import json
import socket
import time

import pytest

from distpatrol.config.load import dump_config, load_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.distributed import train_distributed
from distpatrol.launch.hosted import HostedLearner, HostedRole, HostedWorker
from distpatrol.launch.roles import env_facts, make_env_actor, make_keys, make_learner_actor, make_replay_service
from distpatrol.transport.endpoints import free_tcp_endpoint
from distpatrol.transport.loopback import LoopbackBus, LoopbackTransport
from distpatrol.transport.zenoh import ZenohTransport

ray = pytest.importorskip("ray")
pytestmark = [pytest.mark.ray, pytest.mark.zenoh, pytest.mark.slow]

STEPS = 6


def smoke(*overrides: str) -> ExperimentConfig:
    return load_config(ExperimentConfig, "configs/smoke.yaml", ["backend=ray", "replay.min_size=16", "learner.batch_size=16", *overrides])


@pytest.fixture(scope="module")
def embedded_ray(tmp_path_factory, ray_processes, non_loopback_listeners):
    from distpatrol.launch.ray_backend import start_ray, stop_ray

    before, exposed = ray_processes(), non_loopback_listeners()
    started = start_ray(smoke(), tmp_path_factory.mktemp("ray"))
    ray.get(ray.remote(lambda: 0).options(num_cpus=0.01).remote())  # the node and a worker process are up
    assert non_loopback_listeners() <= exposed, "the embedded Ray listens beyond 127.0.0.1"
    yield
    stop_ray(started)
    deadline = time.monotonic() + 15
    while ray_processes() - before and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not ray_processes() - before, "Ray processes outlived ray.shutdown()"


def _host(role: str, cfg: ExperimentConfig, connect: list[str]):
    from distpatrol.launch.ray_backend import ACTORS, RemoteRole

    handle = ACTORS[role].options(num_cpus=0.01).remote(dump_config(cfg), 0, [], connect)
    return RemoteRole(role, 0, handle)


def test_a_worker_and_a_learner_on_ray_match_their_local_twins(embedded_ray):
    cfg = smoke("metrics.enabled=false")
    keys = make_keys(cfg)
    # local: the roles over the loopback transport
    bus = LoopbackBus()
    local_sent: list[bytes] = []
    LoopbackTransport(bus).subscribe(keys.transitions(0), lambda key, payload: local_sent.append(payload))
    facts = env_facts(cfg)
    service = make_replay_service(cfg, LoopbackTransport(bus), facts=facts)
    actor = make_env_actor(cfg, 0, LoopbackTransport(bus), facts=facts)
    actor.start()
    for _ in range(STEPS):
        actor.step()
    request = service.codec.encode_sample_request(cfg.learner.batch_size, 0.4, 1)
    batch = service.serve_sample(request)
    assert service.codec.decode_sample(batch)[1] is not None
    fixed = LoopbackBus()
    LoopbackTransport(fixed).queryable(keys.sample, lambda payload: batch)
    local_learner = make_learner_actor(cfg, LoopbackTransport(fixed), prefetch=0, facts=facts)
    before = local_learner.weights_digest()
    assert local_learner.update() is not None
    # ray: the same roles in Ray actors, talking to this process over Zenoh
    endpoint = free_tcp_endpoint()
    here = ZenohTransport(listen=[endpoint])
    try:
        remote_sent: list[bytes] = []
        here.subscribe(keys.transitions(0), lambda key, payload: remote_sent.append(payload))
        here.queryable(keys.sample, lambda payload: batch)
        worker, learner = _host("worker", cfg, [endpoint]), _host("learner", cfg, [endpoint])
        assert worker.call(HostedWorker.connect, timeout=120) is True
        worker.call(HostedWorker.start, timeout=120)
        for _ in range(STEPS):
            worker.call(HostedWorker.step, timeout=120)
        deadline = time.monotonic() + 10
        while len(remote_sent) < len(local_sent) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert remote_sent == local_sent, "the Ray worker published other transitions than its local twin"
        assert learner.call(HostedLearner.weights_digest, timeout=120) == before
        assert learner.call(HostedLearner.update, timeout=120) is not None
        assert learner.call(HostedLearner.weights_digest, timeout=120) == local_learner.weights_digest()
        for role in (worker, learner):
            role.call(HostedRole.close, timeout=60)
            ray.kill(role.handle)
    finally:
        here.close()


def test_a_smoke_run_trains_and_every_message_is_accounted_for(embedded_ray, tmp_path):
    # the insert credits hold the workers back until the learner samples: it trains however busy the machine is
    cfg = smoke("train.workers=2", "train.episodes=8", "train.eval_every=1000", "train.checkpoint_every=4",
                "replay.samples_per_insert=1.0", "replay.error_buffer=16")
    record = train_distributed(cfg, tmp_path)
    assert (record.final_checkpoint / "policy.safetensors").is_file()
    assert len(record.episodes) >= cfg.train.episodes
    roles = json.loads((tmp_path / "train_log.json").read_text())["roles"]
    sent = sum(w["messages_sent"] for w in roles["workers"])
    replay = roles["replay"]
    assert sent > 0 and replay["messages"] + sum(replay["dropped"].values()) == sent
    assert replay["gaps"] == 0 and replay["dropped"] == {}
    assert roles["learner"]["updates"] > 0 and roles["learner"]["weights_published"] >= 1
    assert all(w["weights_applied"] >= 1 for w in roles["workers"])
    assert roles["driver"]["worker_restarts"] == 0 and roles["driver"]["episodes"] >= cfg.train.episodes
    # inserts never led the samples by more than the error buffer and a step of each worker (leaving out the
    # ones excused while the learner, on a busy machine, asked for nothing past replay.learner_timeout_s)
    step = cfg.env.batch * cfg.env.n_agents
    lead = replay["inserted"] - replay["excused"] - cfg.replay.min_size - replay["sampled"] / cfg.replay.samples_per_insert
    assert lead <= cfg.replay.error_buffer + 2 * step and replay["credits_published"] > 0, replay
    targets = json.loads((tmp_path / "prometheus_targets.json").read_text())
    assert sorted(t["labels"]["role"] for t in targets) == ["driver", "learner", "replay", "worker", "worker"]
    for target in targets:  # every metrics port is closed again
        host, port = target["targets"][0].split(":")
        with pytest.raises(ConnectionRefusedError):
            socket.create_connection((host, int(port)), timeout=2)


def test_two_replay_shards_on_ray_each_take_their_workers_serve_and_snapshot(embedded_ray, tmp_path):
    cfg = smoke("train.workers=2", "replay.shards=2", "ray.replay_cpus=0.125", "train.episodes=6", "train.eval_every=1000",
                "train.checkpoint_every=1000", "replay.samples_per_insert=1.0", "replay.error_buffer=16")
    record = train_distributed(cfg, tmp_path, log=io.StringIO())
    roles = json.loads((tmp_path / "train_log.json").read_text())["roles"]
    shards, workers = roles["replay"]["shards"], roles["workers"]
    for k, shard in enumerate(shards):  # worker k writes to shard k only, and every message arrived
        assert shard["messages"] == workers[k]["messages_sent"] > 0 and shard["dropped"] == {} and shard["gaps"] == 0
        assert shard["samples_served"] > 0 and shard["priority_updates"] > 0 and shard["credits_published"] > 0, shard
        assert (tmp_path / "replay" / f"shard_{k}" / "final" / "replay.json").is_file()
    assert roles["replay"]["messages"] == sum(w["messages_sent"] for w in workers)
    assert roles["learner"]["updates"] > 0 and (record.final_checkpoint / "policy.safetensors").is_file()
    targets = json.loads((tmp_path / "prometheus_targets.json").read_text())
    assert sorted(t["labels"]["role"] for t in targets) == ["driver", "learner", "replay", "replay", "worker", "worker"]


def test_a_ray_run_resumes_from_its_checkpoint(embedded_ray, tmp_path):
    first = train_distributed(smoke("train.episodes=4", "train.eval_every=1000"), tmp_path)
    state = json.loads((first.final_checkpoint / "state.json").read_text())
    again = train_distributed(smoke("train.episodes=12", "train.eval_every=1000"), tmp_path, resume=first.final_checkpoint)
    resumed = json.loads((again.final_checkpoint / "state.json").read_text())
    # the learner carries on from its count (it may do no update before 8 more episodes end on a busy machine)
    assert resumed["updates"] >= state["updates"] > 0 and resumed["counters"]["episodes"] >= 12
    assert again.episodes[: len(first.episodes)] == first.episodes
    before = state["counters"]["workers"][0]
    after = resumed["counters"]["workers"][0]
    assert after["episodes_started"] > before["episodes_started"]
    # every lake's episode counter (and so its episode seeds) carries on from the checkpoint
    assert all(a > b for a, b in zip(after["lake_episodes"], before["lake_episodes"]))


def test_a_killed_worker_is_restarted_and_its_stream_goes_on(embedded_ray, tmp_path):
    import io
    import os
    import signal

    killed: list[int] = []
    targets_before: list = []

    def kill_worker_once(stats, elapsed):
        if not killed:
            targets_before.extend(json.loads((tmp_path / "prometheus_targets.json").read_text()))
            killed.append(stats["workers"][0]["pid"])
            os.kill(killed[0], signal.SIGKILL)

    def worker_target(targets: list) -> list:
        return [t["targets"] for t in targets if t["labels"] == {"role": "worker", "id": "0"}]

    log = io.StringIO()
    cfg = smoke("train.workers=2", "train.episodes=200", "train.eval_every=1000")
    record = train_distributed(cfg, tmp_path, log=log, on_status=kill_worker_once)
    assert killed and "worker 0 crashed and is being restarted (1)" in log.getvalue()
    # the restarted worker serves its metrics on a new port, and the targets file says so
    targets_after = json.loads((tmp_path / "prometheus_targets.json").read_text())
    assert len(worker_target(targets_before)) == len(worker_target(targets_after)) == 1
    assert worker_target(targets_after) != worker_target(targets_before) and len(targets_after) == len(targets_before)
    roles = json.loads((tmp_path / "train_log.json").read_text())["roles"]
    restarted = roles["workers"][0]
    assert restarted["pid"] != killed[0] and restarted["messages_sent"] > 0
    assert roles["replay"]["gaps"] == 0 and roles["replay"]["dropped"] == {}
    assert len(record.episodes) >= cfg.train.episodes


@pytest.mark.long  # 3 minutes: after the default run (make test-long)
def test_chaos_worker_kill_short(embedded_ray, tmp_path):
    from distpatrol.chaos.worker_kill import chaos_worker_kill

    cfg = smoke("train.workers=2")
    # 80 s per run: kills are due from 13 s to 50 s, so a restart that holds the driver's poll loop for
    # up to half a minute (a slow day) still leaves room for the second kill
    result = chaos_worker_kill(cfg, tmp_path, minutes=1.25, period_s=8.0, warm_up_s=5.0, log=io.StringIO())
    assert result["kills"] >= 2 and result["all_recovered"], result
    assert result["with_kills"]["updates"] > 0 and result["fault_free"]["ingested"] > 0
    log = json.loads((tmp_path / "with_kills" / "train_log.json").read_text())
    assert log["roles"]["replay"]["dropped"] == {}  # a killed worker's stream restarts at seq 0: no gap is a drop


@pytest.mark.long  # half a minute: after the default run (make test-long)
def test_online_vae_training_on_ray_reaches_every_worker(embedded_ray, tmp_path, tiny_vae):
    lake, weights = tiny_vae
    cfg = smoke(
        f"env.map={lake}", "env.estimator=vae_unet", f"env.estimator_weights={weights}", "vae.online=true",
        "vae.examples_every=2", "vae.online_every=2", "vae.online_batch=4", "vae.online_buffer=8", "vae.weights_every=1",
        "vae.perceptual=none", "vae.threads=1", "train.workers=2", "train.episodes=40", "train.eval_every=1000",
        "train.checkpoint_every=1000",
    )
    train_distributed(cfg, tmp_path)
    roles = json.loads((tmp_path / "train_log.json").read_text())["roles"]
    learner, workers = roles["learner"], roles["workers"]
    sent = sum(w["vae_examples_sent"] for w in workers)
    assert 0 < learner["vae_examples_received"] <= sent and learner["dropped"] == {}  # over Zenoh, from both workers
    assert learner["vae_updates"] >= 2 and learner["vae_weights_published"] >= 1
    assert all(w["vae_weights_applied"] >= 1 and 1 <= w["vae_version"] <= learner["vae_version"] for w in workers), workers
