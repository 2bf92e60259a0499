# Settings of the API and the workers (the same keys as deploy/imaginarium.env). Secrets live in
# the Secrets imaginarium-amqp (key url) and imaginarium-api (key token), created out of band.
apiVersion: v1
kind: ConfigMap
metadata: { name: imaginarium-config }
data:
  IMAGINARIUM_QUEUE_PREFIX: imaginarium
  IMAGINARIUM_DATASET: /data/dataset
  IMAGINARIUM_INPUT_ROOTS: /data/inputs
  IMAGINARIUM_PREFETCH: "1"
  IMAGINARIUM_METRICS_LISTEN: 0.0.0.0:9464
  IMAGINARIUM_API_LISTEN: 0.0.0.0:8080
  IMAGINARIUM_API_STATE: /state
