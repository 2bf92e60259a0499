apiVersion: apps/v1
kind: Deployment
metadata: { name: imaginarium-worker }
spec:
  replicas: 1
  selector: { matchLabels: { app: imaginarium-worker } }
  template:
    metadata: { labels: { app: imaginarium-worker } }
    spec:
      terminationGracePeriodSeconds: 120
      containers:
        - name: worker
          image: imaginarium:latest
          args: ["worker", "--dataset", "/data/dataset", "--catalog", "/data/catalog", "--index", "/data/index", "--prefetch", "1"]
          env:
            - name: IMAGINARIUM_AMQP
              valueFrom: { secretKeyRef: { name: imaginarium-amqp, key: url } }
          resources:
            requests: { cpu: "2", memory: 4Gi }
          volumeMounts: [{ name: data, mountPath: /data }]
      volumes:
        - name: data
          persistentVolumeClaim: { claimName: imaginarium-data }
---
# Scale workers on queue length (KEDA): one worker per 20 waiting jobs, up to 32.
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
