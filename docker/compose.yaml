# docker compose -f docker/compose.yaml up --build
# Scale out with: docker compose -f docker/compose.yaml up --scale fovea=3 (behind your proxy).
services:
  fovea:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: fovea:latest
    environment:
      FOVEA_ADDR: 0.0.0.0:8080
      FOVEA_WORKERS: "2"
      FOVEA_QUEUE: "8"
      FOVEA_DEADLINE_MS: "30000"
      FOVEA_DRAIN_DELAY: "15"
      FOVEA_MAX_BODY_BYTES: "134217728"
      FOVEA_MAX_PIXELS: "33554432"
    ports:
      - "8080:8080"
    stop_signal: SIGTERM
    # The drain delay (15 s) plus the deadline (30 s), with margin.
    stop_grace_period: 60s
    read_only: true
    cap_drop: [ALL]
    security_opt: ["no-new-privileges:true"]
    deploy:
      resources:
        limits:
          cpus: "2"
          memory: 4g
    healthcheck:
      test: ["CMD", "/usr/local/bin/fovea", "health"]
      interval: 10s
      timeout: 3s
      retries: 3
      start_period: 5s
