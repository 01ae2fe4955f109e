#!/usr/bin/env bash
# The laptop's half as plain processes: a Zenoh router listening on port 7447 of every interface (the
# robot connects to it), then mapping, planner, predictor and mpc as its clients. Binaries from PATH, else
# from target/release. Ctrl-C stops them all. Then, from any shell: `bvip guide --goal 17.5,5.0`.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
deploy="$(dirname "$here")"
root="$(dirname "$deploy")"
PATH="$PATH:$root/target/release"
export BVIP_CONFIG="${BVIP_CONFIG:-$deploy/bvip.toml}"
export BVIP_MAPPING__MAP="${BVIP_MAPPING__MAP:-$deploy/maps/hall.yaml}"
export BVIP_PREDICTOR__MODELS_DIR="$root/onnx/models" BVIP_MPC__MODELS_DIR="$root/onnx/models"
export BVIP_PREDICTOR__HMP_MODEL="${BVIP_HMP_MODEL:-cnn}" BVIP_MPC__HMP_MODEL=cnn
# Every other BVIP_* variable is configuration to the services (BVIP_<TABLE>__<KEY>): this one is not.
unset BVIP_HMP_MODEL
trap 'kill $(jobs -p) 2>/dev/null; wait' EXIT INT TERM
bvip router --mode router --listen tcp/0.0.0.0:7447 &
until bvip --mode client --connect tcp/127.0.0.1:7447 alive >/dev/null 2>&1; do sleep 0.5; done
for service in mapping planner predictor mpc; do
  "bvip-$service" --mode client --connect tcp/127.0.0.1:7447 &
done
wait
