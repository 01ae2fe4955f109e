#!/usr/bin/env bash
# The whole model pipeline: simulated datasets -> train (K-fold CV + final) -> export -> evaluate.
# Writes onnx/data/ (datasets, not committed), onnx/runs/ (checkpoints, not committed),
# onnx/models/ and onnx/results/. Every number it produces is simulated.
set -euo pipefail
cd "$(dirname "$0")"
BVIP=${BVIP_BIN:-../target/release/bvip}
# BVIP_* variables are the binary's configuration overrides, and BIN is no table of it.
unset BVIP_BIN
if [ ! -x "$BVIP" ]; then
  cargo build --release --locked -p bvip-cli
fi
MINUTES=${MINUTES:-10}
FOLDS=${FOLDS:-5}
"$BVIP" sim dataset --protocol hmp --people 10 --minutes "$MINUTES" --seed 1 --out data/hmp
"$BVIP" sim dataset --protocol hmp --people 10 --minutes 2 --seed 2 --held-out --out data/hmp_heldout
# The RDM has no people: its held-out set is robot sessions with another seed.
"$BVIP" sim dataset --protocol rdm --people 10 --minutes "$MINUTES" --seed 1 --out data/rdm
"$BVIP" sim dataset --protocol rdm --people 10 --minutes 2 --seed 2 --out data/rdm_heldout
for task in hmp rdm; do
  python -m bvip_models train --task "$task" --dataset "data/$task" --folds "$FOLDS"
  python -m bvip_models export --task "$task" --heldout "data/${task}_heldout"
  python -m bvip_models evaluate --task "$task" --dataset "data/$task" --heldout "data/${task}_heldout"
done
python -m bvip_models reference --models models
