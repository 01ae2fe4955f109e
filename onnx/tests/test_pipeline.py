"""A few training steps of every architecture, export, and onnxruntime against PyTorch."""

import json

import numpy as np
import onnxruntime as ort
import pytest
import torch

from bvip_models import data, evaluate, nets, pipeline, spec, train


@pytest.fixture(autouse=True)
def tiny_budget(monkeypatch):
    tiny = {a: dict(b, steps=2, epochs=2) for a, b in train.BUDGET.items()}
    monkeypatch.setattr(train, "BUDGET", tiny)
    torch.set_num_threads(1)


def _dataset(request, task):
    return data.load(request.getfixturevalue(f"{task}_dir"), task)


CASES = [(t, a) for t in ("hmp", "rdm") for a in spec.ARCHITECTURES[t]]


@pytest.mark.parametrize("task,arch", CASES)
def test_train_export_matches_torch(request, tmp_path, task, arch):
    ds = _dataset(request, task)
    vols = ds.volunteers()
    model, info = train.fit(arch, ds.task, ds.of(vols[:-1]), ds.of(vols[-1:]), seed=3)
    if arch in spec.LEARNED or arch == "geoc":
        assert np.isfinite(info["history"][-1]["train_loss"])
    seg = ds.segments[0]
    window = spec.window_of(arch)
    ends = np.arange(window - 1, min(len(seg.targets), window + 40))
    x = data.windows(seg, ends, window)
    with torch.no_grad():
        want = model(torch.from_numpy(x)).numpy()
    assert np.isfinite(want).all()
    for variant in pipeline._variants(arch):
        path = tmp_path / pipeline.file_name(task, arch, variant)
        pipeline.export_model(model, arch, ds.task, variant, path)
        sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        if variant == "fixed":
            got = np.concatenate([sess.run(None, {"inputs": x[i : i + 1]})[0] for i in range(len(x))])
        elif variant == "batch":
            got = sess.run(None, {"inputs": x})[0]
        else:
            seq = sess.run(None, {"inputs": seg.inputs[None, : ends[-1] + 1]})[0][0]
            got = seq[ends]
        np.testing.assert_allclose(got, want, atol=1e-5, rtol=1e-5, err_msg=f"{path.name}")


def test_trained_tcn_saves_and_reloads(request, tmp_path):
    """A weight-normalised module does not pickle: the saved TCN has its norms folded, same outputs."""
    ds = _dataset(request, "hmp")
    model, _ = train.fit("tcn", ds.task, ds.segments, None, seed=2)
    torch.save(nets.without_weight_norm(model, ds.task), tmp_path / "final.pt")
    again = torch.load(tmp_path / "final.pt", weights_only=False)
    x = torch.from_numpy(ds.segments[0].inputs[None, : spec.TCN_RECEPTIVE_FIELD].copy())
    with torch.no_grad():
        np.testing.assert_allclose(again(x).numpy(), model(x).numpy(), atol=1e-5)


def test_tcn_is_causal_and_streams_like_its_window(request):
    """Changing a future input never changes a past output, and the sequence form at row k equals the
    window form on the window ending at k (the receptive field is the window)."""
    ds = _dataset(request, "hmp")
    model, _ = train.fit("tcn", ds.task, ds.segments, None, seed=1)
    seg = ds.segments[0]
    n = spec.TCN_RECEPTIVE_FIELD + 30
    x = torch.from_numpy(seg.inputs[None, :n].copy())
    with torch.no_grad():
        seq = nets.Sequence(model)(x)[0].numpy()
        x2 = x.clone()
        x2[0, -5:, :] += 3.0
        seq2 = nets.Sequence(model)(x2)[0].numpy()
        np.testing.assert_allclose(seq[:-5], seq2[:-5], atol=1e-6)
        assert not np.allclose(seq[-5:], seq2[-5:])
        k = n - 1
        window = x[:, k - spec.TCN_RECEPTIVE_FIELD + 1 : k + 1]
        np.testing.assert_allclose(model(window)[0].numpy(), seq[k], atol=1e-5)


def test_folds_split_by_volunteer():
    vols = [f"v{i:02}" for i in range(1, 11)]
    folds = data.folds(vols, 5)
    tested = []
    for f in folds:
        assert not set(f["train"]) & set(f["test"])
        assert not set(f["val"]) & (set(f["test"]) | set(f["train"]))
        assert len(f["train"]) + len(f["val"]) + len(f["test"]) == 10
        tested += f["test"]
    assert sorted(tested) == vols
    with pytest.raises(data.DatasetError, match="folds need"):
        data.folds(vols[:4], 5)


def test_rotation_augmentation_preserves_norms():
    x = np.random.default_rng(0).normal(size=(7, 4)).astype(np.float32)
    pairs = data.planar_pairs(spec.HMP.inputs)
    assert pairs == [(0, 1), (2, 3)]
    r = data.rotate(x, 0.7, pairs)
    np.testing.assert_allclose(np.hypot(r[:, 0], r[:, 1]), np.hypot(x[:, 0], x[:, 1]), rtol=1e-5)
    np.testing.assert_allclose(data.rotate(r, -0.7, pairs), x, atol=1e-5)


def test_metrics_joint_error_is_mean_of_components():
    truth = np.zeros((4, 2))
    pred = np.array([[0.1, 0.0], [-0.1, 0.0], [0.1, 0.3], [-0.1, -0.3]])
    m = evaluate.metrics(spec.HMP, pred, truth)
    assert m["e_vx"] == pytest.approx(0.1)
    assert m["e_vy"] == pytest.approx(np.sqrt(0.09 / 2))
    assert m["e"] == pytest.approx((m["e_vx"] + m["e_vy"]) / 2)


def test_bad_datasets_name_the_file(tmp_path, hmp_dir):
    with pytest.raises(data.DatasetError, match="manifest.json: not found"):
        data.load(tmp_path)
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(data.DatasetError, match="not JSON"):
        data.load(tmp_path)
    with pytest.raises(data.DatasetError, match="expected 'rdm'"):
        data.load(hmp_dir, "rdm")
    manifest = json.loads((hmp_dir / "manifest.json").read_text())
    broken = tmp_path / "broken"
    broken.mkdir()
    first = manifest["files"][0]["file"]
    text = (hmp_dir / first).read_text().replace("human_vx_mps", "speed", 1)
    (broken / first).write_text(text)
    manifest["files"] = manifest["files"][:1]
    (broken / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(data.DatasetError, match=f"{first}: missing columns"):
        data.load(broken)
