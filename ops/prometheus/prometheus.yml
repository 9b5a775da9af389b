# Prometheus for distpatrol runs: scrapes every role a run lists in its prometheus_targets.json.
#
#   prometheus --config.file=ops/prometheus/prometheus.yml \
#              --web.listen-address=127.0.0.1:9090 --storage.tsdb.path=runs/.prometheus
#
# Which runs: Prometheus allows a `*` in the last path segment of a file_sd pattern only, so it
# cannot glob runs/*/*/prometheus_targets.json. Link each run you want to watch into targets/
# (relative paths here are resolved against this file's folder, whatever the working directory):
#
#   ln -s "$PWD/runs/smoke/20250101-120000/prometheus_targets.json" ops/prometheus/targets/smoke-20250101-120000.json
#
# The link's name becomes the `run` label. A link may be made before the run writes its file;
# Prometheus reads it on its next refresh. Remove the link once the run is over (its ports are
# closed, and `up` for its targets drops to 0).
global:
  scrape_interval: 5s
  scrape_timeout: 4s
  evaluation_interval: 5s

rule_files:
  - alerts.yml

scrape_configs:
  - job_name: distpatrol
    # The roles already label every series with role and id, the same values the targets file
    # carries; honouring them keeps `role`/`id` (not `exported_role`) and gives the process_*
    # series the target's labels.
    honor_labels: true
    file_sd_configs:
      - files: ["targets/*.json"]
        refresh_interval: 10s
    relabel_configs:
      - source_labels: [__meta_filepath]
        regex: ".*/([^/]+)\\.json"
        target_label: run
        replacement: "$1"
