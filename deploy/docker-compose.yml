# A local neatwalk cluster: one coordinator, any number of workers.
#
#   cp deploy/tokens.env.example deploy/tokens.env   # then put real tokens in it
#   docker-compose -f deploy/docker-compose.yml up -d --scale worker=3
#   coordinator --addr http://127.0.0.1:50051 --token "$CLIENT_TOKEN" submit assets/experiments/xor.toml
#
# The image is built by deploy/test-compose.sh (or by hand, see README "Deployment").
services:
  coordinator:
    image: ${NEATWALK_IMAGE:-neatwalk:latest}
    command: ["coordinator", "serve", "--listen", "0.0.0.0:50051", "--data", "/data/store"]
    # NEATWALK_CLIENT_TOKEN and NEATWALK_WORKER_TOKEN.
    env_file: ${NEATWALK_ENV_FILE:-tokens.env}
    environment:
      RUST_LOG: ${RUST_LOG:-info}
    volumes:
      - coordinator-data:/data
    ports:
      - "${NEATWALK_PORT:-50051}:50051"
    healthcheck:
      # Our own gRPC health check, from inside the container.
      test: ["CMD", "coordinator", "--addr", "http://127.0.0.1:50051", "health"]
      interval: 2s
      timeout: 5s
      retries: 30
      start_period: 2s
    restart: unless-stopped

  worker:
    image: ${NEATWALK_IMAGE:-neatwalk:latest}
    command: ["worker", "--connect", "http://coordinator:50051"]
    env_file: ${NEATWALK_ENV_FILE:-tokens.env}
    environment:
      RUST_LOG: ${RUST_LOG:-info}
      # Threads per worker container; 0: one per core the container sees.
      NEATWALK_WORKER_THREADS: ${NEATWALK_WORKER_THREADS:-0}
    depends_on:
      coordinator:
        condition: service_healthy
    restart: unless-stopped

volumes:
  coordinator-data:
