# IMAGINARIUM_API_TOKEN=... docker compose -f deploy/compose.yaml up --scale worker=4
# Settings: deploy/imaginarium.env; secrets: the environment of `compose up`.
services:
  rabbitmq:
    image: rabbitmq:3.13.7-management
    ports: ["5672:5672", "15672:15672"]
    environment:
      RABBITMQ_DEFAULT_USER: ${RABBITMQ_USER:-guest}
      RABBITMQ_DEFAULT_PASS: ${RABBITMQ_PASS:-guest}
    volumes: ["broker:/var/lib/rabbitmq"]
    healthcheck:
      test: ["CMD", "rabbitmq-diagnostics", "-q", "ping"]
      interval: 5s
      retries: 20
  worker:
    build: { context: .., dockerfile: deploy/Containerfile }
    command: ["worker", "--catalog", "/data/catalog", "--index", "/data/index"]
    env_file: imaginarium.env
    environment:
      IMAGINARIUM_AMQP: amqp://${RABBITMQ_USER:-guest}:${RABBITMQ_PASS:-guest}@rabbitmq:5672/%2f
    volumes: ["data:/data"]
    depends_on:
      rabbitmq: { condition: service_healthy }
    stop_signal: SIGTERM
    stop_grace_period: 120s
    deploy:
      replicas: 2
  api:
    build: { context: .., dockerfile: deploy/Containerfile }
    command: ["api"]
    env_file: imaginarium.env
    environment:
      IMAGINARIUM_AMQP: amqp://${RABBITMQ_USER:-guest}:${RABBITMQ_PASS:-guest}@rabbitmq:5672/%2f
      IMAGINARIUM_API_TOKEN: ${IMAGINARIUM_API_TOKEN:?set IMAGINARIUM_API_TOKEN}
    ports: ["8080:8080"]
    volumes: ["data:/data", "api-state:/state"]
    depends_on:
      rabbitmq: { condition: service_healthy }
    healthcheck:
      test: ["CMD", "imaginarium", "--version"]
      interval: 30s
volumes:
  data: {}
  broker: {}
  api-state: {}
