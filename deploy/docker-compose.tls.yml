# TLS for the local cluster, on top of docker-compose.yml:
#
#   mkdir -p deploy/certs   # ca.pem, server.pem, server.key (a CA of your own is fine)
#   docker-compose -f deploy/docker-compose.yml -f deploy/docker-compose.tls.yml up -d --scale worker=3
#   coordinator --addr https://localhost:50051 --tls-ca deploy/certs/ca.pem health
#
# The server certificate must name `coordinator` (what workers connect to) and
# `localhost` (the health check and clients on the host).
services:
  coordinator:
    command: ["coordinator", "serve", "--listen", "0.0.0.0:50051", "--data", "/data/store",
              "--tls-cert", "/certs/server.pem", "--tls-key", "/certs/server.key"]
    volumes:
      - ${NEATWALK_CERTS:-./certs}:/certs:ro
    healthcheck:
      test: ["CMD", "coordinator", "--addr", "https://localhost:50051", "--tls-ca", "/certs/ca.pem", "health"]

  worker:
    command: ["worker", "--connect", "https://coordinator:50051", "--tls-ca", "/certs/ca.pem"]
    volumes:
      - ${NEATWALK_CERTS:-./certs}:/certs:ro
