# The whole guiding loop on one machine: the laptop's half (deploy/laptop/: a Zenoh router, mapping,
# planner, predictor, mpc and `bvip guide`, which sends the goal, shows the run and prints the summary)
# and the robot's (deploy/robot/: the gateway on its simulation backend), each service in its container.
# Every figure it prints is simulated.
#
#   deploy/docker/rootfs.sh && docker compose up --build --exit-code-from guide
#
# rootfs.sh stages the image's root filesystem from the release build (no base image, no registry);
# compose builds the image FROM scratch on it (deploy/docker/Dockerfile.rootfs). Compose v1's
# `docker-compose` (Debian 12's package) reads the same files.
#
# Each service is its own container: stop, replace or restart one (`docker compose restart predictor`)
# and the others go on; the gateway holds the robot safely while commands are missing. The configuration
# is deploy/ (mounted read-only): deploy/bvip.toml for every service's settings. The services are defined
# once, in the two halves; here they are only put together (extends does not carry depends_on).

x-after-router: &after-router
  depends_on:
    router:
      condition: service_healthy

services:
  router:
    extends: { file: deploy/laptop/docker-compose.yml, service: router }
  mapping:
    extends: { file: deploy/laptop/docker-compose.yml, service: mapping }
    <<: *after-router
  planner:
    extends: { file: deploy/laptop/docker-compose.yml, service: planner }
    <<: *after-router
  predictor:
    extends: { file: deploy/laptop/docker-compose.yml, service: predictor }
    <<: *after-router
  mpc:
    extends: { file: deploy/laptop/docker-compose.yml, service: mpc }
    <<: *after-router
  guide:
    extends: { file: deploy/laptop/docker-compose.yml, service: guide }
    <<: *after-router
  gateway:
    extends: { file: deploy/robot/docker-compose.yml, service: gateway }
    <<: *after-router

# The gateway's state (its e-stop latch), declared with it in deploy/robot/.
volumes:
  gateway-state:
