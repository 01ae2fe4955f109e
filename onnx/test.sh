#!/usr/bin/env bash
# Runs the model pipeline's tests and tests/python (pytest) in the project's virtual environment, made by onnx/venv.sh
# on first use. Arguments go to pytest. The tests that run the Rust side need its release build
# (cargo build --release --locked --workspace --bins) in CARGO_TARGET_DIR or target/.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
python=$("$here/venv.sh")
cd "$here"
# With no arguments: the pipeline's tests and the project's other Python checks (tests/python).
if [[ $# -eq 0 ]]; then
  set -- . ../tests/python
fi
exec "$python" -m pytest -q "$@"
