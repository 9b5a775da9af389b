# One training run on Kubernetes: KubeRay creates the Ray cluster, runs the entrypoint as a Ray
# job, and deletes the cluster when the job ends (run folders stay on the distpatrol-runs volume).
#
#   kubectl create secret generic distpatrol-ray-token --from-literal=auth_token="$(openssl rand -hex 32)"
#   kubectl apply -f deploy/kuberay/rayjob.yaml
#   kubectl get rayjob distpatrol-train -w                # jobStatus: SUCCEEDED
#   kubectl logs -l job-name=distpatrol-train -f          # the submitter streams the job's logs
#
# The cluster spec is the one of raycluster.yaml (same image, token Secret and volume).
apiVersion: ray.io/v1
kind: RayJob
metadata:
  name: distpatrol-train
  labels:
    app.kubernetes.io/name: distpatrol
spec:
  entrypoint: python /home/ray/distpatrol/deploy/ray/entrypoint.py --config configs/cluster.yaml
  shutdownAfterJobFinishes: true
  ttlSecondsAfterFinished: 300
  activeDeadlineSeconds: 86400
  submitterConfig:
    backoffLimit: 0
  # The submitter runs `ray job submit` against the head and needs the token as well.
  submitterPodTemplate:
    spec:
      restartPolicy: Never
      containers:
        - name: ray-job-submitter
          image: ghcr.io/OWNER/distpatrol:0.1.0
          env:
            - name: RAY_AUTH_MODE
              value: token
            - name: RAY_AUTH_TOKEN
              valueFrom:
                secretKeyRef:
                  name: distpatrol-ray-token
                  key: auth_token
          resources:
            requests:
              cpu: 200m
              memory: 512Mi
            limits:
              cpu: "1"
              memory: 1Gi
  rayClusterSpec:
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
        minReplicas: 2
        maxReplicas: 2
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
