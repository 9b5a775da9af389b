# Alert rules for distpatrol runs (loaded by prometheus.yml; unit-tested by alerts_test.yml with
# `promtool test rules ops/prometheus/alerts_test.yml`). Thresholds suit the shipped configs; tune
# them per experiment. Every series carries run, role and id.
groups:
  - name: distpatrol
    rules:
      - alert: DistpatrolTargetDown
        expr: up{job="distpatrol"} == 0
        for: 1m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.role }} {{ $labels.id }} of run {{ $labels.run }} does not answer scrapes"
          description: >-
            The role's /metrics endpoint has been unreachable for a minute: the role crashed, the run
            ended (remove its link from ops/prometheus/targets/), or a restarted worker came back on a
            new port.

      - alert: DistpatrolLearnerStalled
        expr: increase(distpatrol_learner_updates_total{role="learner"}[5m]) == 0
        for: 5m
        labels:
          severity: critical
        annotations:
          summary: "learner of run {{ $labels.run }} made no update for 10 minutes"
          description: >-
            distpatrol_learner_updates_total has not grown. The replay service may still be below
            replay.min_size, the rate limiter may block it, or sample requests time out (see
            distpatrol_messages_dropped_total{role="learner"}).

      - alert: DistpatrolNoIngest
        expr: sum by (run) (increase(distpatrol_replay_inserted_total{role="replay"}[5m])) == 0
        for: 5m
        labels:
          severity: critical
        annotations:
          summary: "replay service of run {{ $labels.run }} inserted no transition for 10 minutes"
          description: >-
            No agent-transition reached the replay buffer: the workers are down or blocked, or every
            message is rejected (see distpatrol_messages_dropped_total{role="replay"}).

      - alert: DistpatrolTransitionGaps
        expr: increase(distpatrol_transition_gaps_total{role="replay"}[5m]) > 0
        labels:
          severity: warning
        annotations:
          summary: "run {{ $labels.run }} lost {{ $value | printf \"%.0f\" }} transition messages in 5 minutes"
          description: >-
            The replay service saw holes in the workers' message sequences: messages were lost in
            transport (congestion drops, a router restart, a worker crash).

      - alert: DistpatrolMessagesRejected
        expr: sum by (run, role, id, reason) (increase(distpatrol_messages_dropped_total[5m])) > 0
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.role }} {{ $labels.id }} of run {{ $labels.run }} rejected messages ({{ $labels.reason }})"
          description: >-
            Messages failed validation or timed out, by reason. Malformed messages on a secured run
            point at a version mismatch or a misbehaving peer.

      - alert: DistpatrolWorkerRestarted
        expr: increase(distpatrol_worker_restarts_total{role="driver"}[15m]) > 0
        labels:
          severity: warning
        annotations:
          summary: "an env worker of run {{ $labels.run }} crashed and was restarted"
          description: >-
            The driver restarted {{ $value | printf "%.0f" }} worker(s) in the last 15 minutes; see the
            Ray logs under /tmp/ray/session_latest/logs.

      - alert: DistpatrolWorkerRestartLoop
        expr: increase(distpatrol_worker_restarts_total{role="driver"}[15m]) >= 3
        labels:
          severity: critical
        annotations:
          summary: "env workers of run {{ $labels.run }} keep crashing"
          description: >-
            Three or more restarts in 15 minutes: a crash loop (Ray restarts without limit unless
            ray.max_restarts is set); see the Ray logs under /tmp/ray/session_latest/logs.

      - alert: DistpatrolPolicyLagHigh
        expr: distpatrol_policy_lag_updates{role="driver"} > 200
        for: 5m
        labels:
          severity: warning
        annotations:
          summary: "workers of run {{ $labels.run }} act with weights {{ $value | printf \"%.0f\" }} updates old"
          description: >-
            The workers' policies trail the learner by more than 200 updates: weight messages are
            lost or slow, or train.weights_every is large. Tune the threshold to the experiment.

      - alert: DistpatrolReplayNearlyFull
        expr: distpatrol_replay_size{role="replay"} / distpatrol_replay_capacity{role="replay"} > 0.95
        for: 10m
        labels:
          severity: info
        annotations:
          summary: "replay buffer of run {{ $labels.run }} is {{ $value | humanizePercentage }} full"
          description: >-
            From here on the oldest transitions are overwritten (expected in long runs; a surprise in
            runs meant to keep their whole history).

      - alert: DistpatrolLearnerStarved
        expr: rate(distpatrol_learner_sample_wait_seconds_total{role="learner"}[5m]) > 0.5
        for: 10m
        labels:
          severity: info
        annotations:
          summary: "learner of run {{ $labels.run }} waits for samples {{ $value | humanizePercentage }} of the time"
          description: >-
            The learner is bound by the replay service or the sample transport: add workers, raise
            transport.prefetch, or check the rate limiter (replay.samples_per_insert).

      - alert: DistpatrolRoleRestarted
        expr: increase(distpatrol_role_restarts_total{role="driver"}[15m]) > 0
        labels:
          severity: warning
        annotations:
          summary: "the replay service or the learner of run {{ $labels.run }} crashed and was restarted"
          description: >-
            A restarted replay service is refilled from its newest snapshot (the messages since are
            counted as gaps); a restarted learner reloads its newest checkpoint.

      - alert: DistpatrolReplayUnreachable
        expr: distpatrol_learner_replay_unreachable_seconds{role="learner"} > 30
        labels:
          severity: critical
        annotations:
          summary: "the learner of run {{ $labels.run }} has had no answer from the replay service for {{ $value | printf \"%.0f\" }} s"
          description: >-
            Its sample requests time out: the replay service is down, restarting, or cut off from the
            learner's Zenoh session.
