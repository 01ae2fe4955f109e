# The whole guiding loop on one machine: a Zenoh router, the five services (the gateway on its simulation
# backend) and `bvip guide`, which sends the goal, shows the run and prints the summary (simulated).
#
#   deploy/docker/build-image.sh                 # once: the image, with no registry (README: how long)
#   docker-compose up --exit-code-from guide     # or `docker compose` with Compose v2
#
# Each service is its own container: stop, replace or restart one (`docker-compose restart predictor`)
# and the others go on; the gateway holds the robot safely while commands are missing. The configuration
# is deploy/ (mounted read-only): deploy/bvip.toml for every service's settings; the scenario below.

x-service: &service
  image: ${BVIP_IMAGE:-bvip:local}
  restart: unless-stopped
  volumes:
    - ./deploy:/opt/bvip/deploy:ro
  depends_on:
    router:
      condition: service_healthy

x-env: &env
  RUST_LOG: ${RUST_LOG:-info}
  BVIP_CONFIG: /opt/bvip/deploy/bvip.toml

x-health: &health
  interval: 5s
  timeout: 5s
  retries: 12
  start_period: 5s

services:
  router:
    image: ${BVIP_IMAGE:-bvip:local}
    restart: unless-stopped
    volumes:
      - ./deploy:/opt/bvip/deploy:ro
    environment: *env
    command: ["bvip", "router", "--mode", "router", "--listen", "tcp/0.0.0.0:7447"]
    healthcheck:
      <<: *health
      test: ["CMD", "bvip", "--mode", "client", "--connect", "tcp/127.0.0.1:7447", "alive"]

  gateway:
    <<: *service
    environment:
      <<: *env
      # The default scenario: the project's hall, volunteer v05, the robot at (3.2, 3.0) facing the goal.
      BVIP_GATEWAY__SIM__MAP: /opt/bvip/deploy/maps/hall.yaml
      BVIP_GATEWAY__SIM__PERSON: ${BVIP_PERSON:-v05}
      BVIP_GATEWAY__SIM__ROBOT_X_M: "3.2"
      BVIP_GATEWAY__SIM__ROBOT_Y_M: "3.0"
      BVIP_GATEWAY__SIM__ROBOT_YAW_RAD: "0.1390"
    command: ["bvip-gateway", "--mode", "client", "--connect", "tcp/router:7447"]
    healthcheck:
      <<: *health
      test: ["CMD", "bvip", "--mode", "client", "--connect", "tcp/router:7447", "alive", "gateway"]

  mapping:
    <<: *service
    environment:
      <<: *env
      BVIP_MAPPING__MAP: /opt/bvip/deploy/maps/hall.yaml
    command: ["bvip-mapping", "--mode", "client", "--connect", "tcp/router:7447"]
    healthcheck:
      <<: *health
      test: ["CMD", "bvip", "--mode", "client", "--connect", "tcp/router:7447", "alive", "mapping"]

  planner:
    <<: *service
    environment: *env
    command: ["bvip-planner", "--mode", "client", "--connect", "tcp/router:7447"]
    healthcheck:
      <<: *health
      test: ["CMD", "bvip", "--mode", "client", "--connect", "tcp/router:7447", "alive", "planner"]

  predictor:
    <<: *service
    environment:
      <<: *env
      BVIP_PREDICTOR__MODELS_DIR: /opt/bvip/onnx/models
      BVIP_PREDICTOR__HMP_MODEL: ${BVIP_HMP_MODEL:-cnn}
    command: ["bvip-predictor", "--mode", "client", "--connect", "tcp/router:7447"]
    healthcheck:
      <<: *health
      test: ["CMD", "bvip", "--mode", "client", "--connect", "tcp/router:7447", "alive", "predictor"]

  mpc:
    <<: *service
    environment:
      <<: *env
      BVIP_MPC__MODELS_DIR: /opt/bvip/onnx/models
      BVIP_MPC__HMP_MODEL: cnn
    command: ["bvip-mpc", "--mode", "client", "--connect", "tcp/router:7447"]
    healthcheck:
      <<: *health
      test: ["CMD", "bvip", "--mode", "client", "--connect", "tcp/router:7447", "alive", "mpc"]

  guide:
    image: ${BVIP_IMAGE:-bvip:local}
    restart: "no"
    volumes:
      - ./deploy:/opt/bvip/deploy:ro
    environment: *env
    depends_on:
      router:
        condition: service_healthy
    command: ["bvip", "--mode", "client", "--connect", "tcp/router:7447", "guide", "--goal", "17.5,5.0",
              "--timeout", "${BVIP_GUIDE_TIMEOUT:-180}", "--summary", "/tmp/summary.json"]
