# Unit tests of alerts.yml: promtool test rules ops/prometheus/alerts_test.yml
rule_files:
  - alerts.yml

evaluation_interval: 1m

tests:
  # A healthy run: everything grows, nothing fires.
  - interval: 1m
    input_series:
      - series: 'up{job="distpatrol",run="r",role="learner",id="0"}'
        values: "1x30"
      - series: 'distpatrol_learner_updates_total{job="distpatrol",run="r",role="learner",id="0"}'
        values: "0+100x30"
      - series: 'distpatrol_replay_inserted_total{job="distpatrol",run="r",role="replay",id="0"}'
        values: "0+500x30"
      - series: 'distpatrol_transition_gaps_total{job="distpatrol",run="r",role="replay",id="0"}'
        values: "0x30"
      - series: 'distpatrol_messages_dropped_total{job="distpatrol",run="r",role="replay",id="0",reason="shape"}'
        values: "0x30"
      - series: 'distpatrol_worker_restarts_total{job="distpatrol",run="r",role="driver",id="0"}'
        values: "0x30"
      - series: 'distpatrol_policy_lag_updates{job="distpatrol",run="r",role="driver",id="0"}'
        values: "20x30"
      - series: 'distpatrol_replay_size{job="distpatrol",run="r",role="replay",id="0"}'
        values: "0+100x30"
      - series: 'distpatrol_replay_capacity{job="distpatrol",run="r",role="replay",id="0"}'
        values: "5000x30"
      - series: 'distpatrol_learner_sample_wait_seconds_total{job="distpatrol",run="r",role="learner",id="0"}'
        values: "0+6x30"
    alert_rule_test:
      - {eval_time: 30m, alertname: DistpatrolTargetDown, exp_alerts: []}
      - {eval_time: 30m, alertname: DistpatrolLearnerStalled, exp_alerts: []}
      - {eval_time: 30m, alertname: DistpatrolNoIngest, exp_alerts: []}
      - {eval_time: 30m, alertname: DistpatrolTransitionGaps, exp_alerts: []}
      - {eval_time: 30m, alertname: DistpatrolMessagesRejected, exp_alerts: []}
      - {eval_time: 30m, alertname: DistpatrolWorkerRestarted, exp_alerts: []}
      - {eval_time: 30m, alertname: DistpatrolPolicyLagHigh, exp_alerts: []}
      - {eval_time: 30m, alertname: DistpatrolReplayNearlyFull, exp_alerts: []}
      - {eval_time: 30m, alertname: DistpatrolLearnerStarved, exp_alerts: []}

  # A run in trouble: each symptom fires its alert.
  - interval: 1m
    input_series:
      - series: 'up{job="distpatrol",run="r",role="worker",id="1"}'
        values: "1x10 0x10"
      - series: 'distpatrol_learner_updates_total{job="distpatrol",run="r",role="learner",id="0"}'
        values: "0+10x5 50x20"
      - series: 'distpatrol_replay_inserted_total{job="distpatrol",run="r",role="replay",id="0"}'
        values: "0+10x5 50x20"
      - series: 'distpatrol_transition_gaps_total{job="distpatrol",run="r",role="replay",id="0"}'
        values: "0x10 4x10"
      - series: 'distpatrol_messages_dropped_total{job="distpatrol",run="r",role="replay",id="0",reason="shape"}'
        values: "0x10 2x10"
      - series: 'distpatrol_worker_restarts_total{job="distpatrol",run="r",role="driver",id="0"}'
        values: "0x10 1x10"
      - series: 'distpatrol_policy_lag_updates{job="distpatrol",run="r",role="driver",id="0"}'
        values: "20x5 500x15"
      - series: 'distpatrol_replay_size{job="distpatrol",run="r",role="replay",id="0"}'
        values: "4990x20"
      - series: 'distpatrol_replay_capacity{job="distpatrol",run="r",role="replay",id="0"}'
        values: "5000x20"
      - series: 'distpatrol_learner_sample_wait_seconds_total{job="distpatrol",run="r",role="learner",id="0"}'
        values: "0+54x20"
    alert_rule_test:
      - eval_time: 13m
        alertname: DistpatrolTargetDown
        exp_alerts:
          - exp_labels: {severity: warning, job: distpatrol, run: r, role: worker, id: "1"}
            exp_annotations:
              summary: "worker 1 of run r does not answer scrapes"
              description: "The role's /metrics endpoint has been unreachable for a minute: the role crashed, the run ended (remove its link from ops/prometheus/targets/), or a restarted worker came back on a new port."
      - eval_time: 17m
        alertname: DistpatrolLearnerStalled
        exp_alerts:
          - exp_labels: {severity: critical, job: distpatrol, run: r, role: learner, id: "0"}
            exp_annotations:
              summary: "learner of run r made no update for 10 minutes"
              description: 'distpatrol_learner_updates_total has not grown. The replay service may still be below replay.min_size, the rate limiter may block it, or sample requests time out (see distpatrol_messages_dropped_total{role="learner"}).'
      - eval_time: 17m
        alertname: DistpatrolNoIngest
        exp_alerts:
          - exp_labels: {severity: critical, run: r}
            exp_annotations:
              summary: "replay service of run r inserted no transition for 10 minutes"
              description: 'No agent-transition reached the replay buffer: the workers are down or blocked, or every message is rejected (see distpatrol_messages_dropped_total{role="replay"}).'
      - eval_time: 12m
        alertname: DistpatrolTransitionGaps
        exp_alerts:
          - exp_labels: {severity: warning, job: distpatrol, run: r, role: replay, id: "0"}
            exp_annotations:
              summary: "run r lost 4 transition messages in 5 minutes"
              description: "The replay service saw holes in the workers' message sequences: messages were lost in transport (congestion drops, a router restart, a worker crash)."
      - eval_time: 12m
        alertname: DistpatrolMessagesRejected
        exp_alerts:
          - exp_labels: {severity: warning, run: r, role: replay, id: "0", reason: shape}
            exp_annotations:
              summary: "replay 0 of run r rejected messages (shape)"
              description: 'Messages failed validation or timed out, by reason. Malformed messages on a secured run point at a version mismatch or a misbehaving peer.'
      - eval_time: 12m
        alertname: DistpatrolWorkerRestarted
        exp_alerts:
          - exp_labels: {severity: warning, job: distpatrol, run: r, role: driver, id: "0"}
            exp_annotations:
              summary: "an env worker of run r crashed and was restarted"
              description: 'The driver restarted 1 worker(s) in the last 15 minutes; see the Ray logs under /tmp/ray/session_latest/logs.'
      - eval_time: 12m
        alertname: DistpatrolWorkerRestartLoop
        exp_alerts: []
      - eval_time: 12m
        alertname: DistpatrolPolicyLagHigh
        exp_alerts:
          - exp_labels: {severity: warning, job: distpatrol, run: r, role: driver, id: "0"}
            exp_annotations:
              summary: "workers of run r act with weights 500 updates old"
              description: "The workers' policies trail the learner by more than 200 updates: weight messages are lost or slow, or train.weights_every is large. Tune the threshold to the experiment."
      - eval_time: 15m
        alertname: DistpatrolReplayNearlyFull
        exp_alerts:
          - exp_labels: {severity: info, job: distpatrol, run: r, role: replay, id: "0"}
            exp_annotations:
              summary: "replay buffer of run r is 99.8% full"
              description: 'From here on the oldest transitions are overwritten (expected in long runs; a surprise in runs meant to keep their whole history).'
      - eval_time: 15m
        alertname: DistpatrolLearnerStarved
        exp_alerts:
          - exp_labels: {severity: info, job: distpatrol, run: r, role: learner, id: "0"}
            exp_annotations:
              summary: "learner of run r waits for samples 90% of the time"
              description: 'The learner is bound by the replay service or the sample transport: add workers, raise transport.prefetch, or check the rate limiter (replay.samples_per_insert).'

  # Three restarts within 15 minutes: the restart-loop alert fires beside the single-restart one.
  - interval: 1m
    input_series:
      - series: 'distpatrol_worker_restarts_total{job="distpatrol",run="r",role="driver",id="0"}'
        values: "0x5 1x2 2x2 3x10"
    alert_rule_test:
      - eval_time: 12m
        alertname: DistpatrolWorkerRestartLoop
        exp_alerts:
          - exp_labels: {severity: critical, job: distpatrol, run: r, role: driver, id: "0"}
            exp_annotations:
              summary: "env workers of run r keep crashing"
              description: "Three or more restarts in 15 minutes: a crash loop (Ray restarts without limit unless ray.max_restarts is set); see the Ray logs under /tmp/ray/session_latest/logs."

  # The replay service killed: the learner gets no answers for a while, the driver restarts it.
  - interval: 1m
    input_series:
      - series: 'distpatrol_role_restarts_total{job="distpatrol",run="r",role="driver",id="0"}'
        values: "0x5 1x10"
      - series: 'distpatrol_learner_replay_unreachable_seconds{job="distpatrol",run="r",role="learner",id="0"}'
        values: "0x3 60 120 0x10"
    alert_rule_test:
      - eval_time: 3m
        alertname: DistpatrolReplayUnreachable
        exp_alerts: []
      - eval_time: 4m
        alertname: DistpatrolReplayUnreachable
        exp_alerts:
          - exp_labels: {severity: critical, job: distpatrol, run: r, role: learner, id: "0"}
            exp_annotations:
              summary: "the learner of run r has had no answer from the replay service for 60 s"
              description: "Its sample requests time out: the replay service is down, restarting, or cut off from the learner's Zenoh session."
      - eval_time: 8m
        alertname: DistpatrolRoleRestarted
        exp_alerts:
          - exp_labels: {severity: warning, job: distpatrol, run: r, role: driver, id: "0"}
            exp_annotations:
              summary: "the replay service or the learner of run r crashed and was restarted"
              description: "A restarted replay service is refilled from its newest snapshot (the messages since are counted as gaps); a restarted learner reloads its newest checkpoint."
      - eval_time: 8m
        alertname: DistpatrolReplayUnreachable
        exp_alerts: []
