#!/usr/bin/env bash
# The laptop's half as plain processes: a Zenoh router listening on port 7447 of every interface (the
# robot connects to it), then mapping, planner, predictor and mpc as its clients. Binaries from PATH, else
# from target/release (under CARGO_TARGET_DIR when set). Ctrl-C stops them all. Then, from any shell:
#   bvip --tls deploy/tls/certs/operator --mode client --connect quic/localhost:7447 guide --goal 17.5,5.0
# The link is mutual TLS (Zenoh's QUIC transport, UDP) with the router's access control, each service
# with its own bundle from deploy/tls/make-certs.sh in BVIP_CERTS (default deploy/tls/certs);
# BVIP_LINK=tcp runs it unsecured (a closed network only). BVIP_PORT moves the router off port 7447.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
deploy="$(dirname "$here")"
root="$(dirname "$deploy")"
PATH="$PATH:${CARGO_TARGET_DIR:-$root/target}/release"
export BVIP_CONFIG="${BVIP_CONFIG:-$deploy/bvip.toml}"
export BVIP_MAPPING__MAP="${BVIP_MAPPING__MAP:-$deploy/maps/hall.yaml}"
export BVIP_PREDICTOR__MODELS__DIR="$root/onnx/models" BVIP_MPC__MODELS__DIR="$root/onnx/models"
export BVIP_PREDICTOR__MODELS__HMP="${BVIP_HMP_MODEL:-cnn}" BVIP_MPC__MODELS__HMP=cnn
# Every other BVIP_* variable is configuration to the services (BVIP_<TABLE>__<KEY>): this one is not.
link="${BVIP_LINK:-quic}"
port="${BVIP_PORT:-7447}"
certs="${BVIP_CERTS:-$deploy/tls/certs}"
services=(mapping planner predictor mpc)
# tls_of ROLE: the flags giving ROLE its own bundle on the secured link, in tls (none on tcp).
tls_of() { tls=(); [ "$link" = tcp ] || tls=(--tls "$certs/$1"); }
case "$link" in
  quic)
    for bundle in router operator "${services[@]}"; do
      [ -f "$certs/$bundle/key.pem" ] || {
        echo "run.sh: no $bundle bundle in $certs: run deploy/tls/make-certs.sh (or BVIP_LINK=tcp)" >&2
        exit 1
      }
    done ;;
  tcp) ;;
  *) echo "run.sh: BVIP_LINK is quic or tcp, not $link" >&2; exit 2 ;;
esac
router_args=()
[ "$link" = tcp ] || router_args=(--tls "$certs/router" --access-control)
unset BVIP_HMP_MODEL BVIP_LINK BVIP_CERTS BVIP_PORT
trap 'kill $(jobs -p) 2>/dev/null; wait' EXIT INT TERM
bvip router --mode router --listen "$link/0.0.0.0:$port" "${router_args[@]}" &
tls_of operator
until bvip --mode client --connect "$link/localhost:$port" "${tls[@]}" alive >/dev/null 2>&1; do
  sleep 0.5
done
for service in "${services[@]}"; do
  tls_of "$service"
  "bvip-$service" --mode client --connect "$link/localhost:$port" "${tls[@]}" &
done
wait
