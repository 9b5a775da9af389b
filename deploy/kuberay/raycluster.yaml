# A long-lived Ray cluster on Kubernetes (KubeRay operator, API ray.io/v1) for distpatrol runs.
#
#   kubectl create secret generic distpatrol-ray-token --from-literal=auth_token="$(openssl rand -hex 32)"
#   kubectl apply -f deploy/kuberay/raycluster.yaml
#   kubectl port-forward service/distpatrol-head-svc 8265:8265      # Jobs API on 127.0.0.1:8265
#   RAY_AUTH_TOKEN="$(kubectl get secret distpatrol-ray-token -o jsonpath='{.data.auth_token}' | base64 -d)" \
#     ray job submit --address http://127.0.0.1:8265 -- \
#     python /home/ray/distpatrol/deploy/ray/entrypoint.py --config configs/cluster.yaml
#   kubectl delete -f deploy/kuberay/raycluster.yaml
#
# The image is deploy/docker/Dockerfile: Ray 2.61.0 on Python 3.11, torch 2.13.0 CPU, distpatrol
# in /home/ray/distpatrol. Run folders go to a ReadWriteMany volume (the claim distpatrol-runs)
# mounted at /mnt/distpatrol on every pod: the learner writes checkpoints where it runs and the
# driver reads them back. Token authentication comes from the Secret above (with KubeRay 1.6 or
# newer, `spec.authOptions: {mode: token}` makes the operator create and wire the Secret instead).
apiVersion: ray.io/v1
kind: RayCluster
metadata:
  name: distpatrol
  labels:
    app.kubernetes.io/name: distpatrol
spec:
  rayVersion: "2.61.0"
  headGroupSpec:
    rayStartParams:
      num-cpus: "4"
      disable-usage-stats: "true"
    template:
      spec:
        containers:
          - name: ray-head
            image: ghcr.io/OWNER/distpatrol:0.1.0
            env:
              - name: RAY_AUTH_MODE
                value: token
              - name: RAY_AUTH_TOKEN
                valueFrom:
                  secretKeyRef:
                    name: distpatrol-ray-token
                    key: auth_token
              - name: DISTPATROL_HOME
                value: /home/ray/distpatrol
            ports:
              - containerPort: 6379
                name: gcs-server
              - containerPort: 8265
                name: dashboard
              - containerPort: 10001
                name: client
            resources:
              requests:
                cpu: "4"
                memory: 12Gi
              limits:
                cpu: "4"
                memory: 12Gi
            volumeMounts:
              - name: runs
                mountPath: /mnt/distpatrol
        volumes:
          - name: runs
            persistentVolumeClaim:
              claimName: distpatrol-runs
  workerGroupSpecs:
    - groupName: cpu
      replicas: 2
      minReplicas: 1
      maxReplicas: 8
      rayStartParams:
        num-cpus: "4"
        disable-usage-stats: "true"
      template:
        spec:
          containers:
            - name: ray-worker
              image: ghcr.io/OWNER/distpatrol:0.1.0
              env:
                - name: RAY_AUTH_MODE
                  value: token
                - name: RAY_AUTH_TOKEN
                  valueFrom:
                    secretKeyRef:
                      name: distpatrol-ray-token
                      key: auth_token
              lifecycle:
                preStop:
                  exec:
                    command: ["/bin/sh", "-c", "ray stop"]
              resources:
                requests:
                  cpu: "4"
                  memory: 8Gi
                limits:
                  cpu: "4"
                  memory: 8Gi
              volumeMounts:
                - name: runs
                  mountPath: /mnt/distpatrol
          volumes:
            - name: runs
              persistentVolumeClaim:
                claimName: distpatrol-runs
