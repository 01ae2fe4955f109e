# The laptop's half on the secured link: mutual TLS — Zenoh's QUIC transport (TLS 1.3, UDP port 7447;
# its TCP tls/ link is unsound, eclipse-zenoh/zenoh#2557) with the bundles from deploy/tls/make-certs.sh,
# one per role — and the router's access control (bus.access_control: each role publishes only its own
# topics; only the mpc commands motion and the leash, only the operator's `bvip guide` the goal; anything
# else is denied). Used by default in this folder (.env); on one machine, from the project's root:
#
#   docker-compose -f docker-compose.yml -f deploy/laptop/tls.yml -f deploy/robot/tls.yml up
#
# Each container sees its own bundle only, mounted at /opt/bvip/tls from BVIP_CERTS/<role> (default
# ./deploy/tls/certs, as from the project's root; this folder's .env says ../tls/certs); the rest of
# deploy/tls is hidden under an empty tmpfs, so a service that is taken over cannot borrow another's
# identity. The keys are readable by their owner only, so the containers run as the keys' owner: the
# image's user 10001 (make-certs.sh --owner 10001:10001) unless BVIP_USER says otherwise (e.g.
# BVIP_USER=$(id -u):$(id -g) for bundles made as yourself). Only environment, volumes and the router's
# command, ports and healthcheck change: the services read their bus from the environment.

x-laptop: &laptop
  user: ${BVIP_USER:-10001:10001}
  environment:
    BVIP_BUS__CONNECT: '["quic/router:7447"]'
    BVIP_BUS__TLS: /opt/bvip/tls
  tmpfs:
    - /opt/bvip/deploy/tls

services:
  router:
    <<: *laptop
    environment:
      BVIP_BUS__TLS: /opt/bvip/tls
    volumes:
      - ${BVIP_CERTS:-./deploy/tls/certs}/router:/opt/bvip/tls:ro
    command: ["bvip", "router", "--listen", "quic/0.0.0.0:7447", "--access-control"]
    healthcheck:
      test: ["CMD", "bvip", "--mode", "client", "--connect", "quic/localhost:7447", "alive"]
    ports:
      # QUIC is UDP (the TCP port of docker-compose.yml stays published, with nothing behind it).
      - "${BVIP_ROUTER_PUBLISH:-127.0.0.1:7447}:7447/udp"
  mapping:
    <<: *laptop
    volumes:
      - ${BVIP_CERTS:-./deploy/tls/certs}/mapping:/opt/bvip/tls:ro
  planner:
    <<: *laptop
    volumes:
      - ${BVIP_CERTS:-./deploy/tls/certs}/planner:/opt/bvip/tls:ro
  predictor:
    <<: *laptop
    volumes:
      - ${BVIP_CERTS:-./deploy/tls/certs}/predictor:/opt/bvip/tls:ro
  mpc:
    <<: *laptop
    volumes:
      - ${BVIP_CERTS:-./deploy/tls/certs}/mpc:/opt/bvip/tls:ro
  guide:
    # `bvip guide` sends the goal: the operator's identity.
    <<: *laptop
    volumes:
      - ${BVIP_CERTS:-./deploy/tls/certs}/operator:/opt/bvip/tls:ro
