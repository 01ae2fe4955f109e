# The robot's half on the secured link: mutual TLS (Zenoh's QUIC transport, UDP) with the gateway's own
# bundle (BVIP_CERTS/gateway: made by deploy/tls/make-certs.sh on the laptop and copied to
# deploy/tls/certs/gateway here; this folder's .env says ../tls/certs, the default ./deploy/tls/certs is
# as from the project's root), mounted alone at /opt/bvip/tls with the rest of deploy/tls hidden. The
# router's certificate must name BVIP_LAPTOP (make-certs.sh --router-names). Used by default in this
# folder (.env); see deploy/laptop/tls.yml for one machine.

services:
  gateway:
    # The keys' owner (see deploy/laptop/tls.yml).
    user: ${BVIP_USER:-10001:10001}
    environment:
      BVIP_BUS__CONNECT: '["quic/${BVIP_LAPTOP:-router}:7447"]'
      BVIP_BUS__TLS: /opt/bvip/tls
    tmpfs:
      - /opt/bvip/deploy/tls
    volumes:
      - ${BVIP_CERTS:-./deploy/tls/certs}/gateway:/opt/bvip/tls:ro
