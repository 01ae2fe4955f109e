"""The TCN's last-step form and the re-export of the committed window models from their own weights."""

import json
import shutil
from pathlib import Path

import numpy as np
import onnx
import onnx.numpy_helper
import onnxruntime as ort
import pytest
import torch

from bvip_models import nets, reexport, reference, spec

MODELS = Path(__file__).resolve().parents[1] / "models"


@pytest.mark.parametrize("steps", [spec.TCN_RECEPTIVE_FIELD, spec.TCN_RECEPTIVE_FIELD + 7, 64, 5])
def test_the_last_step_form_is_the_sequence_forms_last_step(steps):
    # Weight norm on, as in training: the strided blocks must read the normalised weights too.
    torch.manual_seed(steps)
    model = nets.Tcn(4, 2).eval()
    x = torch.randn(3, steps, 4)
    with torch.no_grad():
        np.testing.assert_allclose(model(x).numpy(), model.sequence(x)[:, -1, :].numpy(), atol=1e-6)


def test_the_last_step_form_sees_every_step_of_its_receptive_field():
    torch.manual_seed(1)
    model = nets.Tcn(4, 2).eval()
    x = torch.randn(1, spec.TCN_RECEPTIVE_FIELD, 4)
    with torch.no_grad():
        base = model(x)
        for step in (0, 1, 2, 100, spec.TCN_RECEPTIVE_FIELD - 2):
            y = x.clone()
            y[0, step, :] += 1.0
            effect = model(y) - base
            assert torch.any(effect != 0), f"step {step} does not reach the output"
            want = model.sequence(y)[:, -1, :] - model.sequence(x)[:, -1, :]
            np.testing.assert_allclose(effect.numpy(), want.numpy(), atol=1e-7)


@pytest.mark.parametrize("task", ["hmp", "rdm"])
def test_the_committed_tcns_weights_are_read_back_whole(task):
    model = reexport.tcn_from(MODELS / f"{task}_tcn.stream.onnx", spec.TASKS[task])
    sidecar = json.loads((MODELS / f"{task}_tcn.json").read_text())
    x = reference.random_inputs(np.random.default_rng(3), (2, sidecar["window"], len(sidecar["inputs"])), sidecar)
    session = ort.InferenceSession(str(MODELS / f"{task}_tcn.batch.onnx"), providers=["CPUExecutionProvider"])
    with torch.no_grad():
        got = model(torch.from_numpy(x)).numpy()
    np.testing.assert_allclose(got, session.run(None, {"inputs": x})[0], atol=1e-5)


def test_reexport_replaces_the_window_files_only_when_they_agree(tmp_path):
    for f in MODELS.glob("hmp_tcn*"):
        shutil.copy(f, tmp_path / f.name)
    done = reexport.reexport(tmp_path, "hmp", np.random.default_rng(0))
    assert [p.name for p, _ in done] == ["hmp_tcn.onnx", "hmp_tcn.batch.onnx", "hmp_tcn.stream.onnx"]
    assert all(d <= reexport.TOLERANCE for _, d in done)
    # Weights that are not the window models' own are refused, and the old file stays.
    stream = onnx.load(str(tmp_path / "hmp_tcn.stream.onnx"))
    for init in stream.graph.initializer:
        if init.name == "n.core.head.bias":
            value = onnx.numpy_helper.to_array(init) + 0.1
            init.CopyFrom(onnx.numpy_helper.from_array(value.astype(np.float32), init.name))
    onnx.save(stream, str(tmp_path / "hmp_tcn.stream.onnx"))
    before = (tmp_path / "hmp_tcn.onnx").read_bytes()
    with pytest.raises(reexport.ReexportError, match="differs from it by"):
        reexport.reexport(tmp_path, "hmp", np.random.default_rng(0))
    assert (tmp_path / "hmp_tcn.onnx").read_bytes() == before
    assert not (tmp_path / "hmp_tcn.new.onnx").exists()


def test_a_stream_file_without_a_weight_is_refused(tmp_path):
    stream = onnx.load(str(MODELS / "hmp_tcn.stream.onnx"))
    kept = [i for i in stream.graph.initializer if i.name != "n.core.blocks.2.conv1.conv.bias"]
    del stream.graph.initializer[:]
    stream.graph.initializer.extend(kept)
    onnx.save(stream, str(tmp_path / "hmp_tcn.stream.onnx"))
    with pytest.raises(reexport.ReexportError, match="no weights for .*blocks.2.conv1.conv.bias"):
        reexport.tcn_from(tmp_path / "hmp_tcn.stream.onnx", spec.HMP)


@pytest.mark.parametrize("task", ["hmp", "rdm"])
def test_the_stream_files_jacobian_is_autograds(task):
    # The committed stream file's second output against torch's reverse-mode gradient of the sequence
    # form, at a step inside the causal padding and at steps past the receptive field.
    spec_task = spec.TASKS[task]
    model = reexport.tcn_from(MODELS / f"{task}_tcn.stream.onnx", spec_task)
    sidecar = json.loads((MODELS / f"{task}_tcn.stream.json").read_text())
    assert sidecar["jacobian_output"] == "jacobian"
    n_in, n_out = len(spec_task.inputs), len(spec_task.outputs)
    steps = spec.TCN_RECEPTIVE_FIELD + 30
    x = reference.random_inputs(np.random.default_rng(7), (1, steps, n_in), sidecar)
    session = ort.InferenceSession(str(MODELS / f"{task}_tcn.stream.onnx"), providers=["CPUExecutionProvider"])
    velocity, jacobian = session.run(None, {"inputs": x})
    assert jacobian.shape == (1, steps, n_out * n_in)
    sequence = nets.Sequence(model)
    for t in (3, spec.TCN_RECEPTIVE_FIELD, steps - 1):
        xx = torch.from_numpy(x).requires_grad_(True)
        y = sequence(xx)
        want = np.stack([torch.autograd.grad(y[0, t, o], xx, retain_graph=True)[0][0, t].numpy() for o in range(n_out)])
        np.testing.assert_allclose(jacobian[0, t].reshape(n_out, n_in), want, atol=1e-5)
        assert np.abs(want).max() > 1e-3, "a vanishing Jacobian would not test the tangent"
    np.testing.assert_allclose(velocity, sequence(torch.from_numpy(x)).detach().numpy(), atol=1e-5)
