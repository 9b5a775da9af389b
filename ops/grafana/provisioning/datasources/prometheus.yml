# Grafana datasource for distpatrol: the Prometheus of ops/prometheus/prometheus.yml on 127.0.0.1:9090.
# The dashboard finds it by uid (distpatrol-prometheus) through its `datasource` variable.
apiVersion: 1

datasources:
  - name: Prometheus (distpatrol)
    uid: distpatrol-prometheus
    type: prometheus
    access: proxy
    url: http://127.0.0.1:9090
    isDefault: true
    editable: false
    jsonData:
      timeInterval: 5s  # the scrape interval of prometheus.yml: $__rate_interval covers at least four scrapes
