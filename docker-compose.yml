# The T-junction in real time, one container per service, around a Zenoh router.
#   docker compose up --build        results land in ./runs/compose-t_junction/results.json
# Every service runs the same command as `cpod run` starts locally; only the transport differs (client of
# the router instead of peer to peer). The ego's decision mode follows CPOD_EGO_MODE (default: cpod once the
# planner is there, else the driver model).
name: cpod

x-cpod-env: &cpod-env
  CPOD_MODE: client
  CPOD_CONNECT: tcp/router:7447
  CPOD_CLOCK: realtime
  CPOD_RUN_ID: compose-t_junction
  CPOD_SCENARIO: t_junction
  CPOD_SEED: "0"
  CPOD_OUT: /app/runs/compose-t_junction
  CPOD_STARTUP_TIMEOUT_S: "60"

x-cpod-service: &cpod-service
  build: .
  image: cpod:latest
  depends_on:
    router:
      condition: service_started
  volumes:
    - ./runs:/app/runs
  restart: "no"

services:
  router:
    image: eclipse/zenoh:1.10.2   # the same version as the eclipse-zenoh Python package
    command: ["-l", "tcp/0.0.0.0:7447", "--no-multicast-scouting", "--cfg", "transport/shared_memory/enabled:false"]
    ports:
      - "7447:7447"
    restart: "no"

  world:
    <<: *cpod-service
    command: ["python", "-m", "services.world"]
    environment:
      <<: *cpod-env

  v2v_bridge:
    <<: *cpod-service
    command: ["python", "-m", "services.v2v_bridge"]
    environment:
      <<: *cpod-env

  ego:
    <<: *cpod-service
    command: ["python", "-m", "services.ego"]
    environment:
      <<: *cpod-env

  iov-iov:
    <<: *cpod-service
    command: ["python", "-m", "services.iov", "--vehicle", "iov"]
    environment:
      <<: *cpod-env

  iov-hidden:
    <<: *cpod-service
    command: ["python", "-m", "services.iov", "--vehicle", "hidden"]
    environment:
      <<: *cpod-env
