# docker compose -f deploy/compose.yaml up --scale worker=4
services:
  rabbitmq:
    image: rabbitmq:3-management
    ports: ["5672:5672", "15672:15672"]
    environment:
      RABBITMQ_DEFAULT_USER: ${RABBITMQ_USER:-guest}
      RABBITMQ_DEFAULT_PASS: ${RABBITMQ_PASS:-guest}
    healthcheck:
      test: ["CMD", "rabbitmq-diagnostics", "-q", "ping"]
      interval: 5s
      retries: 20
  worker:
    build: { context: .., dockerfile: deploy/Containerfile }
    command: ["worker", "--dataset", "/data/dataset", "--catalog", "/data/catalog", "--index", "/data/index", "--prefetch", "1"]
    environment:
      IMAGINARIUM_AMQP: amqp://${RABBITMQ_USER:-guest}:${RABBITMQ_PASS:-guest}@rabbitmq:5672/%2f
    volumes: ["data:/data"]
    depends_on:
      rabbitmq: { condition: service_healthy }
    stop_signal: SIGTERM
    stop_grace_period: 120s
    deploy:
      replicas: 2
volumes:
  data: {}
