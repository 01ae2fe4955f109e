"""The three steps — train (K-fold cross-validation by volunteer, then the final model), export (ONNX
files and sidecars), evaluate (fresh onnxruntime scores checked against the sidecars, and the reports)."""

import copy
import csv
import json
import time
from pathlib import Path

import numpy as np
import onnx
import torch
from tqdm import tqdm

from . import __version__, data, evaluate, nets, spec, train

#: Metrics the sidecar's must equal a fresh run's within (relative), onnxruntime being deterministic on
#: one thread up to float summation order.
METRIC_TOLERANCE = 1e-4
#: Folds of the cross-validation by default (10 volunteers: 2 test volunteers per fold).
DEFAULT_FOLDS = 5
#: Every n-th held-out target is scored by default (the TCN's fixed window runs one call per target).
HELDOUT_STRIDE = 10


def _run_dir(runs, task, arch):
    return Path(runs) / f"{task}_{arch}"


def train_all(task_name, dataset_dir, archs, folds, seed, runs):
    """Cross-validates each architecture and fits its final model on every volunteer. Writes
    `<runs>/<task>_<arch>/{cv.json, final.pt}`; returns the summaries."""
    ds = data.load(dataset_dir, task_name)
    split = data.folds(ds.volunteers(), folds)
    summaries = {}
    for arch in archs:
        started = time.monotonic()
        per_fold, epochs = [], []
        for f in tqdm(split, desc=f"{task_name} {arch} folds", unit="fold"):
            test = ds.of(f["test"])
            model, info = train.fit(
                arch, ds.task, ds.of(f["train"]), ds.of(f["val"]), seed + f["fold"], progress=f"fold {f['fold']}"
            )
            targets = data.evaluation_targets(test)
            pred = evaluate.predict_torch(model, arch, test, targets)
            m = evaluate.metrics(ds.task, pred, evaluate.truth(test, targets))
            m.update(fold=f["fold"], test=f["test"], val=f["val"], train_s=info["train_s"])
            if "best_epoch" in info:
                m["best_epoch"] = info["best_epoch"]
                epochs.append(info["best_epoch"])
            per_fold.append(m)
        # The final model trains on every volunteer for the folds' median best epoch count.
        final_epochs = int(np.median(epochs)) if epochs else None
        model, info = train.fit(arch, ds.task, ds.segments, None, seed, epochs=final_epochs, progress="final")
        out = _run_dir(runs, task_name, arch)
        out.mkdir(parents=True, exist_ok=True)
        # Weight norms are folded before saving: a parametrized module does not pickle.
        torch.save(nets.without_weight_norm(model, ds.task) if arch == "tcn" else model, out / "final.pt")
        summary = {
            "task": task_name,
            "architecture": arch,
            "folds": folds,
            "per_fold": per_fold,
            "final": {k: v for k, v in info.items() if k != "history"},
            "final_epochs": final_epochs,
            "dataset": str(dataset_dir),
            "manifest_sha256": ds.manifest_sha256,
            "volunteers": ds.volunteers(),
            "minutes": ds.minutes(),
            "seed": seed,
            "wall_s": time.monotonic() - started,
        }
        (out / "cv.json").write_text(json.dumps(summary, indent=2) + "\n")
        summaries[arch] = summary
        tqdm.write(f"{task_name} {arch}: e = {np.mean([m['e'] for m in per_fold]):.4f} m/s over {folds} folds "
                   f"({summary['wall_s']:.0f} s)")
    return summaries


def _variants(arch):
    if arch == "tcn":
        return ("fixed", "batch", "stream")
    return ("fixed", "batch")


def file_name(task, arch, variant):
    """The ONNX file name of one exported variant ("hmp_tcn.onnx", "hmp_tcn.stream.onnx", ...)."""
    return f"{task}_{arch}" + ("" if variant == "fixed" else f".{variant}") + ".onnx"


def _shape(variant, window, channels):
    if variant == "fixed":
        return [1, window, channels]
    if variant == "batch":
        return ["batch", window, channels]
    return [1, "time", channels]


#: The stream files' second output: at every step, the Jacobian of the velocity there with respect to
#: the input row at that step (see `nets.SequenceJacobian`).
JACOBIAN_OUTPUT = "jacobian"


def jacobian_fields(task):
    """The sidecar keys that describe a stream file's Jacobian output."""
    n_in, n_out = len(task.inputs), len(task.outputs)
    return {
        "jacobian_output": JACOBIAN_OUTPUT,
        "jacobian_shape": [1, "time", n_out * n_in],
        "jacobian_layout": "d output[o] at step t / d input[i] at step t, at o * inputs + i",
    }


def export_model(model, arch, task, variant, path):
    """Writes one ONNX file (weights inline, opset `spec.OPSET`, the legacy TorchScript exporter)."""
    model = nets.without_weight_norm(model, task) if arch == "tcn" else copy.deepcopy(model).eval()
    window = spec.window_of(arch)
    c_in = len(task.inputs)
    module = nets.SequenceJacobian(model) if variant == "stream" else model
    example = torch.zeros(1, window, c_in)
    dynamic = None
    outputs = ["velocity"]
    if variant == "batch":
        dynamic = {"inputs": {0: "batch"}, "velocity": {0: "batch"}}
    elif variant == "stream":
        outputs.append(JACOBIAN_OUTPUT)
        dynamic = {"inputs": {1: "time"}, "velocity": {1: "time"}, JACOBIAN_OUTPUT: {1: "time"}}
    torch.onnx.export(
        module,
        (example,),
        str(path),
        input_names=["inputs"],
        output_names=outputs,
        opset_version=spec.OPSET,
        dynamic_axes=dynamic,
        dynamo=False,
    )
    onnx.checker.check_model(onnx.load(str(path)))


def _feature_list(features):
    return [{"name": f.name, "unit": f.unit, "column": f.column} for f in features]


def _cv_summary(per_fold, keys):
    return {
        "folds": len(per_fold),
        "mean": {k: float(np.mean([m[k] for m in per_fold])) for k in keys},
        "std": {k: float(np.std([m[k] for m in per_fold])) for k in keys},
        "per_fold": per_fold,
    }


def metric_keys(task):
    return ["e"] + ["e_" + f.name.split("_", 1)[1] for f in task.outputs]


def heldout_targets(ds, stride):
    return data.evaluation_targets(ds.segments)[::stride]


def export_all(task_name, runs, heldout_dir, out_dir, stride):
    """Exports every trained architecture of a task with a sidecar per file; the sidecar's held-out
    metrics come from that very file through onnxruntime."""
    task = spec.TASKS[task_name]
    held = data.load(heldout_dir, task_name)
    targets = heldout_targets(held, stride)
    truth = evaluate.truth(held.segments, targets)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for arch in spec.ARCHITECTURES[task_name]:
        run = _run_dir(runs, task_name, arch)
        if not (run / "final.pt").exists():
            tqdm.write(f"{run}: not trained, skipped")
            continue
        model = torch.load(run / "final.pt", weights_only=False)
        summary = json.loads((run / "cv.json").read_text())
        for variant in tqdm(_variants(arch), desc=f"export {task_name} {arch}", unit="file"):
            path = out_dir / file_name(task_name, arch, variant)
            export_model(model, arch, task, variant, path)
            window = spec.window_of(arch)
            sidecar = {
                "format": spec.SIDECAR_FORMAT,
                "simulated": True,
                "task": task_name,
                "architecture": arch,
                "variant": variant,
                "onnx": path.name,
                "opset": spec.OPSET,
                "window": window,
                "receptive_field": spec.TCN_RECEPTIVE_FIELD if arch == "tcn" else window,
                "step_s": spec.STEP_S,
                "frame": task.frame,
                "layout": "[batch, time, channel]",
                "input_shape": _shape(variant, window, len(task.inputs)),
                "output_shape": [1, "time", len(task.outputs)] if variant == "stream"
                else [_shape(variant, window, 0)[0], len(task.outputs)],
                "inputs": _feature_list(task.inputs),
                "outputs": _feature_list(task.outputs),
                **(jacobian_fields(task) if variant == "stream" else {}),
                "normalization": _normalization(model),
                "parameters": summary["final"].get("parameters"),
                "training": {
                    "dataset": summary["dataset"],
                    "manifest_sha256": summary["manifest_sha256"],
                    "volunteers": summary["volunteers"],
                    "minutes": summary["minutes"],
                    "epochs": summary["final_epochs"],
                    "seed": summary["seed"],
                    "train_s": summary["final"]["train_s"],
                    "cv_wall_s": summary["wall_s"],
                    "torch": torch.__version__,
                    "bvip_models": __version__,
                },
                "metrics": {"cv": _cv_summary(summary["per_fold"], metric_keys(task))},
            }
            pred = evaluate.predict_onnx(path, sidecar, held.segments, targets)
            m = evaluate.metrics(task, pred, truth)
            m.update(dataset=str(heldout_dir), manifest_sha256=held.manifest_sha256, stride=stride)
            sidecar["metrics"]["heldout"] = m
            path.with_suffix(".json").write_text(json.dumps(sidecar, indent=2) + "\n")
            written.append(path)
    return written


def _normalization(model):
    if not isinstance(model, nets.Normalized):
        return None
    return {k: getattr(model, k).tolist() for k in ("in_mean", "in_std", "out_mean", "out_std")}


def _fmt(mean, std):
    return f"{mean:.4f} ({std:.4f})"


def evaluate_all(task_name, dataset_dir, heldout_dir, models_dir, results_dir):
    """Scores every model file of a task afresh on the held-out set, checks each sidecar's metrics,
    and writes `<results>/<task>.md` and `.csv`. Returns the list of mismatches (empty when all agree)."""
    task = spec.TASKS[task_name]
    ds = data.load(dataset_dir, task_name)
    held = data.load(heldout_dir, task_name)
    keys = metric_keys(task)
    mismatches, rows = [], []
    folds, stride = DEFAULT_FOLDS, HELDOUT_STRIDE
    for arch in spec.ARCHITECTURES[task_name]:
        sidecars = sorted(Path(models_dir).glob(f"{task_name}_{arch}*.json"))
        if not sidecars:
            continue
        fresh = {}
        for side_path in tqdm(sidecars, desc=f"evaluate {task_name} {arch}", unit="file"):
            sidecar = json.loads(side_path.read_text())
            stride = sidecar["metrics"]["heldout"]["stride"]
            targets = heldout_targets(held, stride)
            pred = evaluate.predict_onnx(side_path.with_suffix(".onnx"), sidecar, held.segments, targets)
            m = evaluate.metrics(task, pred, evaluate.truth(held.segments, targets))
            for k in keys:
                want = sidecar["metrics"]["heldout"][k]
                if abs(m[k] - want) > METRIC_TOLERANCE * max(abs(want), 1e-6):
                    mismatches.append(f"{side_path}: held-out {k} is {m[k]:.6g}, the sidecar says {want:.6g}")
            fresh[sidecar["variant"]] = m
            cv = sidecar["metrics"]["cv"]
        folds = cv["folds"]
        rows.append((arch, cv["mean"], cv["std"], fresh["fixed"], sidecar["training"]["cv_wall_s"], cv["per_fold"]))
    # The persistence reference, on the same folds and held-out targets.
    per_fold = []
    for f in data.folds(ds.volunteers(), folds):
        test = ds.of(f["test"])
        targets = data.evaluation_targets(test)
        per_fold.append(evaluate.metrics(task, evaluate.predict_persistence(task, test, targets), evaluate.truth(test, targets)))
    htargets = heldout_targets(held, stride)
    href = evaluate.metrics(task, evaluate.predict_persistence(task, held.segments, htargets), evaluate.truth(held.segments, htargets))
    ref = _cv_summary(per_fold, keys)
    rows.append(("persistence (reference)", ref["mean"], ref["std"], href, 0.0, None))
    _write_report(task, ds, held, folds, stride, rows, keys, Path(results_dir), mismatches)
    return mismatches


def _write_report(task, ds, held, folds, stride, rows, keys, results, mismatches):
    results.mkdir(parents=True, exist_ok=True)
    title = {"hmp": "Human Motion Predictor (paper Table I)", "rdm": "Robot Dynamics Model (paper Table II)"}
    names = {"linear": "Linear", "geoc": "GeoC", "vdcm": "VDCM", "cnn": "CNN", "lstm": "LSTM", "tcn": "TCN"}
    unit = {"e_wz": "rad/s"}
    head = [f"{k} ({unit.get(k, 'm/s')})" for k in keys]
    lines = [
        f"# {title[task.name]} — simulated data",
        "",
        f"**Simulated.** Every number below comes from the project's simulator (`bvip sim dataset`), not from "
        f"real people or a real robot. Cross-validation: {len(ds.volunteers())} simulated "
        + ("volunteers" if task.name == "hmp" else "robot sessions")
        + f", {ds.minutes():.0f} minutes at 50 Hz, {folds} folds split by "
        + ("volunteer" if task.name == "hmp" else "session")
        + f" (no one in both training and test of a fold). Held-out check: {len(held.volunteers())} "
        + ("people the training never saw" if task.name == "hmp" else "sessions with another seed")
        + f", {held.minutes():.0f} minutes, every {stride}th target.",
        "",
        "Errors are root mean square errors of the predicted next velocity (one step, 20 ms ahead); "
        "e is the mean of e_x and e_y as in the paper's tables. Cross-validation columns are mean (std) "
        "across folds; the held-out column is the final model (trained on every volunteer) through "
        "onnxruntime.",
        "",
        "| model | " + " | ".join(head) + " | held-out e (m/s) |",
        "|---|" + "---|" * (len(keys) + 1),
    ]
    for name, mean, std, h, *_ in rows:
        label = names.get(name, name)
        lines.append(f"| {label} | " + " | ".join(_fmt(mean[k], std[k]) for k in keys) + f" | {h['e']:.4f} |")
    learned = [(names[n], m["e"]) for n, m, *_ in rows if n in spec.LEARNED]
    tcn_folds = next((r[5] for r in rows if r[0] == "tcn"), None)
    models = [(names.get(n, n), m["e"]) for n, m, *_ in rows if not n.startswith("persistence")]
    reference = [m["e"] for n, m, *_ in rows if n.startswith("persistence")]
    if models:
        best = min(models, key=lambda t: t[1])
        lines += ["", f"Best by cross-validated e: **{best[0]}**."]
        if best[0] != "TCN":
            lines.append("This does **not** match the paper's ranking (TCN best).")
            if tcn_folds:
                still = sum(1 for f in tcn_folds if f.get("best_epoch") == train.BUDGET["tcn"]["epochs"])
                lines.append(
                    f"The TCN was still improving when its training budget ended "
                    f"({train.BUDGET['tcn']['epochs']} epochs of {train.BUDGET['tcn']['steps']} Adam steps) "
                    f"in {still} of {len(tcn_folds)} folds: within this machine's hour for the whole "
                    "pipeline it is trained least of the three for its size."
                )
        if learned:
            lines.append("Learned models by e: " + ", ".join(f"{n} {e:.4f}" for n, e in sorted(learned, key=lambda t: t[1])) + ".")
        if reference and reference[0] <= best[1]:
            lines += [
                "",
                f"**No model beats the persistence reference** (e = {reference[0]:.4f} m/s, v_{{k+1}} = v_k): "
                "20 ms ahead, on velocities derived with a smoothing differentiator (as the paper derives "
                "them), the next velocity is almost the current one, so this one-step error — the paper's "
                "measure — leaves little for a model to win. What the planners use is a rollout over the "
                "horizon with future tensions, where the models' response to tension matters; this report "
                "does not measure rollouts yet.",
            ]
    lines += [
        "",
        "Training time on this machine (2 cores, cross-validation and final model): "
        + ", ".join(f"{names.get(r[0], r[0])} {r[4]:.0f} s" for r in rows if not r[0].startswith("persistence"))
        + ".",
    ]
    if mismatches:
        lines += ["", "**Sidecar mismatches:**"] + [f"- {m}" for m in mismatches]
    (results / f"{task.name}.md").write_text("\n".join(lines) + "\n")
    with open(results / f"{task.name}.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["model"] + [f"{k}_mean" for k in keys] + [f"{k}_std" for k in keys] + [f"heldout_{k}" for k in keys])
        for name, mean, std, h, *_ in rows:
            w.writerow([name] + [f"{mean[k]:.6f}" for k in keys] + [f"{std[k]:.6f}" for k in keys] + [f"{h[k]:.6f}" for k in keys])
