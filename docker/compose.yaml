# API plus a scalable pool of workers sharing one data volume (one host: SQLite WAL
# needs all processes on the same machine).
#
#   docker compose -f docker/compose.yaml up -d --build
#   docker compose -f docker/compose.yaml up -d --scale worker=4
#   docker compose -f docker/compose.yaml exec api fraglab token --data /data
#
# Requests that reach the API through the published port come from the Docker
# bridge, not from loopback, so reads need the token too (docs/service.md).
name: fraglab

services:
  api:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: fraglab:latest
    command: ["fraglab", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "0", "--data", "/data"]
    ports:
      - "127.0.0.1:8000:8000"
    volumes:
      - fraglab-data:/data
    restart: unless-stopped
    stop_grace_period: 60s

  worker:
    image: fraglab:latest
    command: ["fraglab", "worker", "--workers", "1", "--data", "/data"]
    volumes:
      - fraglab-data:/data
    depends_on:
      api:
        condition: service_healthy
    healthcheck:
      disable: true          # no HTTP server in a worker container
    restart: unless-stopped
    stop_grace_period: 60s   # > --grace (30 s) + margin: running tasks finish or are requeued
    deploy:
      replicas: 2

volumes:
  fraglab-data: {}
