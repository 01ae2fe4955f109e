# The laptop's half on the secured link: mutual TLS — Zenoh's QUIC transport (TLS 1.3, UDP port 7447;
# its TCP tls/ link is unsound, eclipse-zenoh/zenoh#2557) with the bundles from deploy/tls/make-certs.sh
# under deploy/tls/certs/, mounted with the rest of deploy/ — and the router's access control (bus.access_control:
# only the laptop's certificate may command, only the robot's may publish the robot's sensors, anything
# else is denied). Used by default in this folder (.env); on one machine:
#
#   docker-compose -f docker-compose.yml -f deploy/laptop/tls.yml -f deploy/robot/tls.yml up
#
# Only environment and the router's command, ports and healthcheck change: the services read their bus
# from the environment.

# The bundles live in deploy/tls/${BVIP_CERTS_DIR:-certs}/; the keys are readable by their owner only, so
# the containers run as the keys' owner: the image's user 10001 (make-certs.sh --owner 10001) unless
# BVIP_USER says otherwise (e.g. BVIP_USER=$(id -u):$(id -g) for bundles made as yourself).
x-laptop: &laptop
  user: ${BVIP_USER:-10001:10001}
  environment:
    BVIP_BUS__CONNECT: '["quic/router:7447"]'
    BVIP_BUS__TLS: /opt/bvip/deploy/tls/${BVIP_CERTS_DIR:-certs}/laptop

services:
  router:
    user: ${BVIP_USER:-10001:10001}
    command: ["bvip", "router", "--listen", "quic/0.0.0.0:7447", "--access-control"]
    environment:
      BVIP_BUS__TLS: /opt/bvip/deploy/tls/${BVIP_CERTS_DIR:-certs}/router
    healthcheck:
      test: ["CMD", "bvip", "--mode", "client", "--connect", "quic/localhost:7447", "alive"]
    ports:
      # QUIC is UDP (the TCP port of docker-compose.yml stays published, with nothing behind it).
      - "${BVIP_ROUTER_PUBLISH:-127.0.0.1:7447}:7447/udp"
  mapping: *laptop
  planner: *laptop
  predictor: *laptop
  mpc: *laptop
  guide: *laptop
