# Grafana dashboard provider: loads ops/grafana/dashboards/*.json, mounted (or copied) at the path below.
apiVersion: 1

providers:
  - name: distpatrol
    orgId: 1
    folder: distpatrol
    type: file
    disableDeletion: true
    allowUiUpdates: false
    updateIntervalSeconds: 30
    options:
      path: /var/lib/grafana/dashboards/distpatrol
      foldersFromFilesStructure: false
