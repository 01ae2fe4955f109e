#!/usr/bin/env bash
# Starts `bvip router` and the five services on this machine, shows what is on the bus with
# `bvip topics`, then stops everything. Usage: deploy/local/run-all.sh [SECONDS] (default 3).
set -euo pipefail
cd "$(dirname "$0")/../.."
cargo build --locked --workspace --bins --quiet
bin=target/debug
seconds=${1:-3}
pids=()
cleanup() { kill -TERM "${pids[@]}" 2>/dev/null || true; wait "${pids[@]}" 2>/dev/null || true; }
trap cleanup EXIT INT TERM
"$bin/bvip" router & pids+=($!)
sleep 0.5
for service in mapping planner predictor mpc gateway; do
  "$bin/bvip-$service" & pids+=($!)
done
sleep 1
"$bin/bvip" topics --duration "$seconds"
