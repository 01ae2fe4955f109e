#!/usr/bin/env bash
# Makes the model pipeline's Python environment: a virtual environment with onnx/requirements.txt
# installed, at $ONNX_VENV (default onnx/.venv; not a BVIP_* name, since those configure the binaries),
# and prints its python. Installs only when the
# requirements changed since the last install, so it is cheap to call before every use. Needs Python
# 3.11 or newer with its venv module (Debian/Ubuntu: apt install python3-venv).
#
# Usage: onnx/venv.sh            # e.g. "$(onnx/venv.sh)" -m bvip_models.train --help
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
venv=${ONNX_VENV:-$here/.venv}
python=${PYTHON:-python3}
requirements=$here/requirements.txt

if ! "$python" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
  echo "onnx/venv.sh: $python is missing or older than Python 3.11 (set PYTHON=/path/to/python3.11)" >&2
  exit 1
fi
if [[ ! -x "$venv/bin/python" ]]; then
  echo "onnx/venv.sh: making the virtual environment $venv" >&2
  "$python" -m venv "$venv" || {
    echo "onnx/venv.sh: '$python -m venv' failed (Debian/Ubuntu: apt install python3-venv)" >&2
    exit 1
  }
fi
want=$(sha256sum "$requirements" | cut -d' ' -f1)
stamp=$venv/.requirements.sha256
if [[ "$(cat "$stamp" 2>/dev/null)" != "$want" ]]; then
  echo "onnx/venv.sh: installing onnx/requirements.txt into $venv (PyTorch brings several GB)" >&2
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$requirements" >&2
  echo "$want" >"$stamp"
fi
echo "$venv/bin/python"
