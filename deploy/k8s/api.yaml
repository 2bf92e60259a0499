# The job API: one replica (its job-state log is a file on its own volume), behind a Service.
apiVersion: apps/v1
kind: Deployment
metadata: { name: imaginarium-api }
spec:
  replicas: 1
  strategy: { type: Recreate }
  selector: { matchLabels: { app: imaginarium-api } }
  template:
    metadata:
      labels: { app: imaginarium-api }
      annotations: { prometheus.io/scrape: "true", prometheus.io/port: "8080", prometheus.io/path: /metrics }
    spec:
      securityContext: { runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001 }
      containers:
        - name: api
          image: imaginarium:0.1.0
          args: ["api"]
          envFrom: [{ configMapRef: { name: imaginarium-config } }]
          env:
            - name: IMAGINARIUM_AMQP
              valueFrom: { secretKeyRef: { name: imaginarium-amqp, key: url } }
            - name: IMAGINARIUM_API_TOKEN
              valueFrom: { secretKeyRef: { name: imaginarium-api, key: token } }
          ports: [{ name: http, containerPort: 8080 }]
          readinessProbe: { httpGet: { path: /healthz, port: http }, periodSeconds: 5 }
          livenessProbe: { tcpSocket: { port: http }, periodSeconds: 10 }
          securityContext: { allowPrivilegeEscalation: false, readOnlyRootFilesystem: true }
          volumeMounts:
            - { name: data, mountPath: /data, readOnly: true }
            - { name: state, mountPath: /state }
      volumes:
        - name: data
          persistentVolumeClaim: { claimName: imaginarium-data }
        - name: state
          persistentVolumeClaim: { claimName: imaginarium-api-state }
---
apiVersion: v1
kind: Service
metadata: { name: imaginarium-api }
spec:
  selector: { app: imaginarium-api }
  ports: [{ name: http, port: 80, targetPort: http }]
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata: { name: imaginarium-api-state }
spec:
  accessModes: [ReadWriteOnce]
  resources: { requests: { storage: 1Gi } }
