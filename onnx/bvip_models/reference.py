"""Reference inputs and onnxruntime outputs for every model file, so that the Rust models crate's
tract runs can be checked against onnxruntime without Python at test time (`models/reference.json`)."""

import json
from pathlib import Path

import numpy as np

from . import spec

#: Windows per fixed/batch model, steps per stream model.
WINDOWS = 3
STREAM_STEPS = spec.TCN_RECEPTIVE_FIELD + 20
#: Plausible ranges of each unit, for the random inputs.
SCALE = {"m/s": 1.2, "N": 15.0, "rad/s": 0.8}


def random_inputs(rng, shape, sidecar):
    """Inputs of `shape` in each channel's plausible range (by the sidecar's units)."""
    scale = np.array([SCALE[c["unit"]] for c in sidecar["inputs"]], dtype=np.float32)
    # A smooth random walk, closer to real sequences than white noise.
    x = np.cumsum(rng.normal(size=shape).astype(np.float32), axis=-2) * 0.1
    return np.tanh(x) * scale


def write(models_dir, out=None):
    from .evaluate import ort_session

    models_dir = Path(models_dir)
    rng = np.random.default_rng(12345)
    cases = []
    for side_path in sorted(models_dir.glob("*.json")):
        if side_path.name == "reference.json":
            continue
        sidecar = json.loads(side_path.read_text())
        onnx_path = side_path.with_suffix(".onnx")
        session = ort_session(onnx_path)
        c = len(sidecar["inputs"])
        if sidecar["variant"] == "stream":
            x = random_inputs(rng, (1, STREAM_STEPS, c), sidecar)
        elif sidecar["variant"] == "batch":
            x = random_inputs(rng, (WINDOWS, sidecar["window"], c), sidecar)
        else:
            x = random_inputs(rng, (1, sidecar["window"], c), sidecar)
        y, *jacobian = session.run(None, {"inputs": x})
        case = {
            "model": onnx_path.name,
            "task": sidecar["task"],
            "variant": sidecar["variant"],
            "input_shape": list(x.shape),
            "inputs": [float(v) for v in x.ravel()],
            "output_shape": list(y.shape),
            "outputs": [float(v) for v in y.ravel()],
        }
        if jacobian:
            case["jacobian"] = [float(v) for v in jacobian[0].ravel()]
        cases.append(case)
    out = Path(out) if out else models_dir / "reference.json"
    out.write_text(json.dumps({"generator": "onnxruntime", "cases": cases}) + "\n")
    return out
