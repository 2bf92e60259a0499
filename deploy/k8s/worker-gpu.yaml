# GPU workers for batch runs (a render farm): a KEDA ScaledJob starts one Kubernetes Job per 50
# waiting generation jobs, each worker handles up to 500 messages or stops after 60 s without one
# (`--max-jobs`, `--exit-when-idle`), and the pod ends. Needs the NVIDIA device plugin and
# container toolkit on the nodes; the image is deploy/Containerfile.gpu. The perception models
# (depth, segmentation) and their imaginarium.toml come from the read-only models volume.
apiVersion: keda.sh/v1alpha1
kind: ScaledJob
metadata: { name: imaginarium-worker-gpu }
spec:
  maxReplicaCount: 16
  successfulJobsHistoryLimit: 5
  failedJobsHistoryLimit: 5
  jobTargetRef:
    backoffLimit: 2
    template:
      metadata:
        labels: { app: imaginarium-worker-gpu }
        annotations: { prometheus.io/scrape: "true", prometheus.io/port: "9464", prometheus.io/path: /metrics }
      spec:
        restartPolicy: OnFailure
        terminationGracePeriodSeconds: 120
        securityContext: { runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001 }
        containers:
          - name: worker
            image: imaginarium:0.1.0-gpu
            args: ["worker", "--catalog", "/data/catalog", "--index", "/data/index", "--max-jobs", "500", "--exit-when-idle", "60"]
            envFrom: [{ configMapRef: { name: imaginarium-config } }]
            env:
              - name: IMAGINARIUM_AMQP
                valueFrom: { secretKeyRef: { name: imaginarium-amqp, key: url } }
              - { name: NVIDIA_DRIVER_CAPABILITIES, value: "graphics,compute,utility" }
              - { name: WGPU_BACKEND, value: vulkan }
              - { name: IMAGINARIUM_CONFIG, value: /models/imaginarium.toml }
              # Four jobs at once: their pictures go through the depth model as one batch
              # (max_batch in imaginarium.toml) while the CPU optimises the others' layouts.
              - { name: IMAGINARIUM_CONCURRENCY, value: "4" }
            ports: [{ name: metrics, containerPort: 9464 }]
            livenessProbe: { httpGet: { path: /healthz, port: metrics }, periodSeconds: 10 }
            readinessProbe: { httpGet: { path: /readyz, port: metrics }, periodSeconds: 5 }
            securityContext: { allowPrivilegeEscalation: false }
            resources:
              requests: { cpu: "4", memory: 8Gi, nvidia.com/gpu: 1 }
              limits: { nvidia.com/gpu: 1 }
            volumeMounts: [{ name: data, mountPath: /data }, { name: models, mountPath: /models, readOnly: true }]
        volumes:
          - name: data
            persistentVolumeClaim: { claimName: imaginarium-data }
          - name: models
            persistentVolumeClaim: { claimName: imaginarium-models, readOnly: true }
  triggers:
    - type: rabbitmq
      metadata: { queueName: imaginarium.generate, mode: QueueLength, value: "50" }
      authenticationRef: { name: imaginarium-rabbitmq }
