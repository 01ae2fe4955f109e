# The laptop's half of a split deployment: the Zenoh router (published on the host's port 7447, for the
# robot to connect to), mapping, planner, predictor, mpc, and `bvip guide` (sends the goal, shows the run,
# prints the summary; simulated while the robot runs its simulation backend).
#
#   deploy/tls/make-certs.sh --router-names <the laptop's name or address, as the robot dials it>
#   deploy/docker/rootfs.sh                          # the image's root filesystem (release build)
#   cd deploy/laptop && docker compose up --build    # the robot runs deploy/robot/
#
# In this folder, .env adds tls.yml: the robot-laptop link is mutual TLS with access control (only the
# laptop's certificate may command, only the robot's may publish sensors) and the router listens on every
# interface. The same services as plain processes: deploy/laptop/run.sh. The top-level docker-compose.yml
# runs this file and deploy/robot/'s together on one machine (plain TCP, the router on loopback; add
# -f deploy/laptop/tls.yml -f deploy/robot/tls.yml for the secured link).

# No depends_on (a service that extends this file may not have one): a service that finds no router
# exits, and its restart policy starts it again; the top-level file adds the ordering.
# The image: FROM scratch on the root filesystem deploy/docker/rootfs.sh stages (no registry needed);
# `docker compose up --build` rebuilds it. Every service names the same image and the same build.
x-build: &build
  context: ../docker
  dockerfile: Dockerfile.rootfs

x-service: &service
  image: ${BVIP_IMAGE:-bvip:local}
  build: *build
  restart: unless-stopped
  volumes:
    - ..:/opt/bvip/deploy:ro

# The bus settings are environment (BVIP_BUS__*), so that tls.yml and the healthchecks' `bvip alive`
# (which runs with its container's environment) share them.
x-env: &env
  RUST_LOG: ${RUST_LOG:-info,zenoh=warn}
  BVIP_CONFIG: /opt/bvip/deploy/bvip.toml
  BVIP_BUS__MODE: client
  BVIP_BUS__CONNECT: '["tcp/router:7447"]'

x-health: &health
  interval: 5s
  timeout: 5s
  retries: 12
  start_period: 5s

services:
  router:
    image: ${BVIP_IMAGE:-bvip:local}
    build: *build
    restart: unless-stopped
    volumes:
      - ..:/opt/bvip/deploy:ro
    # Its bus as flags, not environment: the healthcheck's client runs with this environment.
    environment:
      RUST_LOG: ${RUST_LOG:-info,zenoh=warn}
      BVIP_CONFIG: /opt/bvip/deploy/bvip.toml
    ports:
      # Where the robot reaches it: the host's port 7447 on loopback; .env here publishes it on every
      # interface, for the robot (BVIP_ROUTER_PUBLISH=127.0.0.1: picks a free port, as the tests do).
      - "${BVIP_ROUTER_PUBLISH:-127.0.0.1:7447}:7447"
    command: ["bvip", "router", "--listen", "tcp/0.0.0.0:7447"]
    healthcheck:
      <<: *health
      test: ["CMD", "bvip", "--mode", "client", "--connect", "tcp/127.0.0.1:7447", "alive"]

  mapping:
    <<: *service
    environment:
      <<: *env
      BVIP_MAPPING__MAP: /opt/bvip/deploy/maps/hall.yaml
    command: ["bvip-mapping"]
    healthcheck:
      <<: *health
      test: ["CMD", "bvip", "alive", "mapping"]

  planner:
    <<: *service
    environment: *env
    command: ["bvip-planner"]
    healthcheck:
      <<: *health
      test: ["CMD", "bvip", "alive", "planner"]

  predictor:
    <<: *service
    environment:
      <<: *env
      BVIP_PREDICTOR__MODELS__DIR: /opt/bvip/onnx/models
      BVIP_PREDICTOR__MODELS__HMP: ${BVIP_HMP_MODEL:-cnn}
    command: ["bvip-predictor"]
    healthcheck:
      <<: *health
      test: ["CMD", "bvip", "alive", "predictor"]

  mpc:
    <<: *service
    environment:
      <<: *env
      BVIP_MPC__MODELS__DIR: /opt/bvip/onnx/models
      BVIP_MPC__MODELS__HMP: cnn
    command: ["bvip-mpc"]
    healthcheck:
      <<: *health
      test: ["CMD", "bvip", "alive", "mpc"]

  guide:
    image: ${BVIP_IMAGE:-bvip:local}
    build: *build
    restart: "no"
    volumes:
      - ..:/opt/bvip/deploy:ro
    environment: *env
    command: ["bvip", "guide", "--goal", "17.5,5.0", "--timeout", "${BVIP_GUIDE_TIMEOUT:-180}",
              "--summary", "/tmp/summary.json"]
