#!/usr/bin/env bash
# Runs the model pipeline's tests (pytest) in the project's virtual environment, made by onnx/venv.sh
# on first use. Arguments go to pytest. The tests that run the Rust side need its release build
# (cargo build --release --locked --workspace --bins) in CARGO_TARGET_DIR or target/.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
python=$("$here/venv.sh")
cd "$here"
exec "$python" -m pytest -q "$@"
