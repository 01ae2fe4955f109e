# The robot's half of a split deployment: the gateway alone (here on its simulation backend), a Zenoh
# client of the laptop's router. The laptop's address is the one thing to edit: BVIP_LAPTOP in
# deploy/robot/.env (or the environment).
#
#   deploy/docker/rootfs.sh                          # the image's root filesystem (release build)
#   cd deploy/robot && docker compose up --build     # the laptop runs deploy/laptop/
#
# In this folder, .env adds tls.yml: mutual TLS to the laptop's router with the robot's bundle
# (deploy/tls/certs/robot, from deploy/tls/make-certs.sh on the laptop, copied here).
# As a plain process: deploy/robot/run.sh. The top-level docker-compose.yml runs this file and
# deploy/laptop/'s together on one machine (there the laptop is the `router` container).

services:
  gateway:
    image: ${BVIP_IMAGE:-bvip:local}
    # FROM scratch on the root filesystem deploy/docker/rootfs.sh stages (no registry needed).
    build:
      context: ../docker
      dockerfile: Dockerfile.rootfs
    restart: unless-stopped
    volumes:
      - ..:/opt/bvip/deploy:ro
      # The e-stop latch outlives the container: a gateway restarted after a crash starts e-stopped.
      - gateway-state:/var/lib/bvip
    # The default scenario: the project's hall, volunteer v05, the robot's start from sim.env.
    env_file: sim.env
    environment:
      RUST_LOG: ${RUST_LOG:-info,zenoh=warn}
      BVIP_CONFIG: /opt/bvip/deploy/bvip.toml
      # The bus as environment, shared with tls.yml and the healthcheck's `bvip alive`.
      BVIP_BUS__MODE: client
      BVIP_BUS__CONNECT: '["tcp/${BVIP_LAPTOP:-router}:7447"]'
      BVIP_GATEWAY__SIM__MAP: /opt/bvip/deploy/maps/hall.yaml
      BVIP_GATEWAY__SIM__PERSON: ${BVIP_PERSON:-v05}
      BVIP_GATEWAY__ESTOP_LATCH_FILE: /var/lib/bvip/estop-latched
    # Both halves on one dev machine as two projects: BVIP_LAPTOP=host.docker.internal reaches the laptop
    # half's router through the port it publishes on the host.
    extra_hosts:
      - "host.docker.internal:host-gateway"
    command: ["bvip-gateway"]
    healthcheck:
      interval: 5s
      timeout: 5s
      retries: 12
      start_period: 5s
      test: ["CMD", "bvip", "alive", "gateway"]

volumes:
  gateway-state:
