apiVersion: apps/v1
kind: Deployment
metadata: { name: imaginarium-worker }
spec:
  replicas: 1
  selector: { matchLabels: { app: imaginarium-worker } }
  template:
    metadata:
      labels: { app: imaginarium-worker }
      annotations: { prometheus.io/scrape: "true", prometheus.io/port: "9464", prometheus.io/path: /metrics }
    spec:
      terminationGracePeriodSeconds: 120
      securityContext: { runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001 }
      containers:
        - name: worker
          image: imaginarium:0.1.0
          args: ["worker", "--catalog", "/data/catalog", "--index", "/data/index"]
          envFrom: [{ configMapRef: { name: imaginarium-config } }]
          env:
            - name: IMAGINARIUM_AMQP
              valueFrom: { secretKeyRef: { name: imaginarium-amqp, key: url } }
          ports: [{ name: metrics, containerPort: 9464 }]
          livenessProbe: { httpGet: { path: /healthz, port: metrics }, periodSeconds: 10 }
          readinessProbe: { httpGet: { path: /readyz, port: metrics }, periodSeconds: 5 }
          securityContext: { allowPrivilegeEscalation: false, readOnlyRootFilesystem: true }
          resources:
            requests: { cpu: "2", memory: 4Gi }
          volumeMounts:
            - { name: data, mountPath: /data }
            - { name: tmp, mountPath: /tmp }
      volumes:
        - name: data
          persistentVolumeClaim: { claimName: imaginarium-data }
        - name: tmp
          emptyDir: {}
---
# Scale workers on queue length (KEDA): one worker per 20 waiting generation jobs or 2 waiting
# index shards, up to 32.
apiVersion: keda.sh/v1alpha1
kind: ScaledObject
metadata: { name: imaginarium-worker }
spec:
  scaleTargetRef: { name: imaginarium-worker }
  minReplicaCount: 1
  maxReplicaCount: 32
  triggers:
    - type: rabbitmq
      metadata: { queueName: imaginarium.generate, mode: QueueLength, value: "20" }
      authenticationRef: { name: imaginarium-rabbitmq }
    - type: rabbitmq
      metadata: { queueName: imaginarium.index, mode: QueueLength, value: "2" }
      authenticationRef: { name: imaginarium-rabbitmq }
