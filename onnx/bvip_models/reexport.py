"""Exports the committed TCN models (`fixed`, `batch` and `stream`) again in the current export form,
from their own weights: no checkpoint and no retraining are needed. The weights are read back from the
model's `stream` file (the sequence form, which keeps every parameter under its module's name; the
PReLU slopes under their node's name). A re-exported file replaces the old one only if onnxruntime gives
the old file's velocity within `TOLERANCE` on random windows; its sidecar is kept, the function being the
same (a stream file's gains the keys of its Jacobian output)."""

import copy
import json
from pathlib import Path

import numpy as np
import onnx
import onnx.numpy_helper
import torch

from . import evaluate, nets, pipeline, reference, spec

#: Largest output difference, in output units, between the old and the re-exported file.
TOLERANCE = 1e-5
#: Random windows each comparison runs.
CHECK_WINDOWS = 8
#: Steps of each random sequence a stream file is compared on (past the receptive field).
STREAM_CHECK_STEPS = spec.TCN_RECEPTIVE_FIELD + 20


class ReexportError(Exception):
    """A model that cannot be exported again faithfully, with the file and the reason."""


def weights_of(stream_path):
    """The parameters of the normalised TCN in `stream_path`, keyed by their names in `nets.Normalized`."""
    graph = onnx.load(str(stream_path)).graph
    init = {i.name: onnx.numpy_helper.to_array(i) for i in graph.initializer}
    weights = {}
    for name, value in init.items():
        # The stream file wraps the model in `nets.Sequence`, whose attribute is `n`.
        if name.startswith("n."):
            weights[name[2:]] = value
    for node in graph.node:
        if node.op_type == "PRelu" and node.input[1] in init:
            # "/blocks/blocks.0/act1/PRelu" (scopes under the core) -> "core.blocks.0.act1.weight"
            parts = [p for p in node.name.split("/") if p and p not in ("n", "core")][:-1]
            dotted = ".".join(parts).replace("blocks.blocks.", "blocks.")
            weights["core." + dotted + ".weight"] = init[node.input[1]].reshape(-1)
    return weights


def tcn_from(stream_path, task):
    """A `nets.Normalized` TCN with the weights of `stream_path`; every parameter must be found."""
    w = weights_of(stream_path)
    model = nets.Normalized(
        nets.Tcn(len(task.inputs), len(task.outputs), norm=False),
        *[w[k] for k in ("in_mean", "in_std", "out_mean", "out_std")],
    )
    state = model.state_dict()
    missing = [k for k in state if k not in w]
    if missing:
        raise ReexportError(f"{stream_path}: no weights for {missing[:4]} ({len(missing)} missing)")
    for k in state:
        if tuple(state[k].shape) != w[k].shape:
            raise ReexportError(f"{stream_path}: {k} has shape {w[k].shape}, the TCN needs {tuple(state[k].shape)}")
    model.load_state_dict({k: torch.from_numpy(np.ascontiguousarray(w[k])) for k in state})
    return model.eval()


def _outputs(path, x, batch):
    """onnxruntime's first output (the velocity) of `path` on `x`, `batch` windows per call (one session)."""
    session = evaluate.ort_session(path)
    return np.concatenate([session.run(None, {"inputs": x[i : i + batch]})[0] for i in range(0, len(x), batch)])


def reexport(models_dir, task_name, rng):
    """Re-exports `task_name`'s TCN window files in `models_dir`; returns (path, largest difference) per file."""
    models_dir = Path(models_dir)
    task = spec.TASKS[task_name]
    stream = models_dir / pipeline.file_name(task_name, "tcn", "stream")
    if not stream.exists():
        raise ReexportError(f"{stream}: missing (the weights are read from it)")
    model = tcn_from(stream, task)
    done = []
    # The stream file last: the window files' weights are read from it.
    for variant in ("fixed", "batch", "stream"):
        path = models_dir / pipeline.file_name(task_name, "tcn", variant)
        sidecar_path = path.with_suffix(".json")
        sidecar = json.loads(sidecar_path.read_text())
        batch = 1 if variant != "batch" else 3
        steps = STREAM_CHECK_STEPS if variant == "stream" else sidecar["window"]
        x = np.concatenate(
            [reference.random_inputs(rng, (batch, steps, len(task.inputs)), sidecar) for _ in range(CHECK_WINDOWS)]
        )
        old = _outputs(path, x, batch)
        fresh = path.with_suffix(".new.onnx")
        pipeline.export_model(copy.deepcopy(model), "tcn", task, variant, fresh)
        new = _outputs(fresh, x, batch)
        diff = float(np.max(np.abs(new - old)))
        if not diff <= TOLERANCE:
            fresh.unlink()
            raise ReexportError(f"{path}: the re-exported model differs from it by {diff:.3g} (> {TOLERANCE})")
        fresh.replace(path)
        if variant == "stream":
            # The same velocity, one output more: the sidecar says so (keys after `outputs`).
            fields = pipeline.jacobian_fields(task)
            ordered = {}
            for key, value in sidecar.items():
                if key not in fields:
                    ordered[key] = value
                if key == "outputs":
                    ordered.update(fields)
            sidecar_path.write_text(json.dumps(ordered, indent=2) + "\n")
        done.append((path, diff))
    return done
