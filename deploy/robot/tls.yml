# The robot's half on the secured link: mutual TLS (Zenoh's QUIC transport, UDP) with the robot's bundle (deploy/tls/certs/robot, made by
# deploy/tls/make-certs.sh on the laptop and copied here). The router's certificate must name
# BVIP_LAPTOP (make-certs.sh --router-names). Used by default in this folder (.env); see
# deploy/laptop/tls.yml for one machine.

services:
  gateway:
    # The keys' owner (see deploy/laptop/tls.yml).
    user: ${BVIP_USER:-10001:10001}
    environment:
      BVIP_BUS__CONNECT: '["quic/${BVIP_LAPTOP:-router}:7447"]'
      BVIP_BUS__TLS: /opt/bvip/deploy/tls/${BVIP_CERTS_DIR:-certs}/robot
