#!/usr/bin/env bash
# The robot's half as a plain process: the gateway (simulation backend, the default scenario), a Zenoh
# client of the laptop's router at BVIP_LAPTOP (deploy/robot/.env, or the environment). Binaries from
# PATH, else from target/release. Every figure it reports is simulated.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
deploy="$(dirname "$here")"
if [ -z "${BVIP_LAPTOP:-}" ]; then
  # shellcheck source=/dev/null
  . "$here/.env"
fi
PATH="$PATH:$(dirname "$deploy")/target/release"
export BVIP_CONFIG="${BVIP_CONFIG:-$deploy/bvip.toml}"
export BVIP_GATEWAY__SIM__MAP="${BVIP_GATEWAY__SIM__MAP:-$deploy/maps/hall.yaml}"
export BVIP_GATEWAY__SIM__PERSON="${BVIP_PERSON:-v05}"
set -a
# shellcheck source=/dev/null
. "$here/sim.env"
set +a
laptop="$BVIP_LAPTOP"
# Every other BVIP_* variable is configuration to the services (BVIP_<TABLE>__<KEY>): these two are not.
unset BVIP_LAPTOP BVIP_PERSON
exec bvip-gateway --mode client --connect "tcp/${laptop}:7447"
