# The T-junction in real time, one container per service, around a Zenoh router.
#
#   docker compose run --rm keygen                    # once: fresh keys (maps, link requests, tokens) in ./deploy/v2v-keys
#   docker compose up --build --exit-code-from world  # the run; returns with the world's exit code
#   docker compose down                               # remove the stopped containers and the network
#
# results land in ./runs/compose-t_junction/results.json. `--exit-code-from world` stops every container
# (the router too) when the world exits: the world is the last service of a run to end (the others stay
# until its liveliness token goes), so nothing is cut short.
#
# Every service runs the same command as `cpod run` starts locally; only the router differs (this one, with
# the deployment's passwords, instead of a router of each run's own). The ego's decision mode follows CPOD_EGO_MODE (default: cpod).
# One image, built once (by the world's build section) and used by every cpod service.
#
# The router logs every service in with its own Zenoh user and password and lets each one use only the keys
# of its role (deploy/zenoh/router.json5; docs/deployment.md). The passwords in deploy/zenoh/ are demo
# values: run `python deploy/zenoh/make_credentials.py` before deploying anywhere that matters. The V2V map
# keys are never derived from the run id here: every service is given CPOD_KEY_DIR, and one without keys
# there stops with one line that says how to make them.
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
  CPOD_KEY_DIR: /keys

x-cpod-service: &cpod-service
  image: cpod:local
  depends_on:
    router:
      condition: service_healthy
  volumes:
    - ./runs:/app/runs
    - ./deploy/v2v-keys:/keys:ro
  restart: "no"

services:
  router:
    image: eclipse/zenoh:1.10.2   # the same version as the eclipse-zenoh Python package
    # router.json5 names its dictionary relative to the working directory: credentials.txt next to it
    working_dir: /etc/zenoh/cpod
    command: ["-c", "/etc/zenoh/cpod/router.json5"]
    volumes:
      - ./deploy/zenoh/router.json5:/etc/zenoh/cpod/router.json5:ro
      - ./deploy/zenoh/credentials.txt:/etc/zenoh/cpod/credentials.txt:ro
    ports:
      - "7447:7447"
    # healthy once something listens on 7447 (0x1D17): the image has a shell and grep but no network tool
    healthcheck:
      test: ["CMD-SHELL", "grep -qsE ':1D17 0+:0000 0A' /proc/net/tcp /proc/net/tcp6"]
      interval: 1s
      timeout: 2s
      retries: 30
      start_period: 1s
    restart: "no"

  # `docker compose run --rm keygen`: an Ed25519 key pair per service and vehicle, into ./deploy/v2v-keys
  keygen:
    image: cpod:local
    build: .
    profiles: ["setup"]
    command: ["cpod", "keygen", "--scenario", "t_junction", "--out", "/keys", "--force"]
    volumes:
      - ./deploy/v2v-keys:/keys
    restart: "no"

  world:
    <<: *cpod-service
    build: .
    command: ["python", "-m", "services.world"]
    environment:
      <<: *cpod-env
      CPOD_ZENOH_USER: world
      CPOD_ZENOH_PASSWORD_FILE: /run/secrets/zenoh_world
    secrets: [zenoh_world]

  v2v_bridge:
    <<: *cpod-service
    command: ["python", "-m", "services.v2v_bridge"]
    environment:
      <<: *cpod-env
      CPOD_ZENOH_USER: v2v_bridge
      CPOD_ZENOH_PASSWORD_FILE: /run/secrets/zenoh_v2v_bridge
    secrets: [zenoh_v2v_bridge]

  ego:
    <<: *cpod-service
    command: ["python", "-m", "services.ego"]
    environment:
      <<: *cpod-env
      CPOD_ZENOH_USER: ego
      CPOD_ZENOH_PASSWORD_FILE: /run/secrets/zenoh_ego
    secrets: [zenoh_ego]

  iov-iov:
    <<: *cpod-service
    command: ["python", "-m", "services.iov", "--vehicle", "iov"]
    environment:
      <<: *cpod-env
      CPOD_ZENOH_USER: iov
      CPOD_ZENOH_PASSWORD_FILE: /run/secrets/zenoh_iov
    secrets: [zenoh_iov]

  iov-hidden:
    <<: *cpod-service
    command: ["python", "-m", "services.iov", "--vehicle", "hidden"]
    environment:
      <<: *cpod-env
      CPOD_ZENOH_USER: hidden
      CPOD_ZENOH_PASSWORD_FILE: /run/secrets/zenoh_hidden
    secrets: [zenoh_hidden]

# one password file per Zenoh user, mounted in its container at /run/secrets/<name>
secrets:
  zenoh_world:
    file: ./deploy/zenoh/secrets/world.password
  zenoh_v2v_bridge:
    file: ./deploy/zenoh/secrets/v2v_bridge.password
  zenoh_ego:
    file: ./deploy/zenoh/secrets/ego.password
  zenoh_iov:
    file: ./deploy/zenoh/secrets/iov.password
  zenoh_hidden:
    file: ./deploy/zenoh/secrets/hidden.password
