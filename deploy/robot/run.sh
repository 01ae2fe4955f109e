#!/usr/bin/env bash
# The robot's half as a plain process: the gateway (simulation backend, the default scenario), a Zenoh
# client of the laptop's router at BVIP_LAPTOP (deploy/robot/.env, or the environment). Binaries from
# PATH, else from target/release (under CARGO_TARGET_DIR when set). Every figure it reports is simulated. The link is mutual TLS (Zenoh's
# QUIC transport, UDP) with the gateway's bundle (BVIP_CERTS/gateway, default deploy/tls/certs/gateway, from
# deploy/tls/make-certs.sh on the laptop); BVIP_LINK=tcp runs it unsecured (a closed network only).
# BVIP_PORT: the router's port if not 7447.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
deploy="$(dirname "$here")"
if [ -z "${BVIP_LAPTOP:-}" ]; then
  # shellcheck source=/dev/null
  . "$here/.env"
fi
PATH="$PATH:${CARGO_TARGET_DIR:-$(dirname "$deploy")/target}/release"
export BVIP_CONFIG="${BVIP_CONFIG:-$deploy/bvip.toml}"
export BVIP_GATEWAY__SIM__MAP="${BVIP_GATEWAY__SIM__MAP:-$deploy/maps/hall.yaml}"
export BVIP_GATEWAY__SIM__PERSON="${BVIP_PERSON:-v05}"
# The e-stop latch outlives the process: a gateway restarted after a crash starts e-stopped.
export BVIP_GATEWAY__ESTOP_LATCH_FILE="${BVIP_GATEWAY__ESTOP_LATCH_FILE:-${XDG_STATE_HOME:-$HOME/.local/state}/bvip/estop-latched}"
set -a
# shellcheck source=/dev/null
. "$here/sim.env"
set +a
laptop="$BVIP_LAPTOP"
link="${BVIP_LINK:-quic}"
port="${BVIP_PORT:-7447}"
certs="${BVIP_CERTS:-$deploy/tls/certs}"
tls_args=()
case "$link" in
  quic)
    [ -f "$certs/gateway/key.pem" ] || {
      echo "run.sh: no gateway bundle in $certs/gateway: copy it from the laptop's make-certs.sh (or BVIP_LINK=tcp)" >&2
      exit 1
    }
    tls_args=(--tls "$certs/gateway") ;;
  tcp) ;;
  *) echo "run.sh: BVIP_LINK is quic or tcp, not $link" >&2; exit 2 ;;
esac
# Every other BVIP_* variable is configuration to the services (BVIP_<TABLE>__<KEY>): these are not.
unset BVIP_LAPTOP BVIP_PERSON BVIP_LINK BVIP_CERTS BVIP_PORT
exec bvip-gateway --mode client --connect "$link/${laptop}:$port" "${tls_args[@]}"
