"""Full-window latency of every fixed model under onnxruntime, for the Rust `predictor` benchmark's
same-run comparison: `python3 -m bvip_models.ort_latency --models DIR [--repeats N] [--threads 1]`
prints one JSON object {model file: {"p50_us", "p99_us", "count"}}.

Each session runs single-threaded by default (intra- and inter-op threads 1, sequential execution),
as tract runs; inputs are the same smooth random walks as the reference outputs; the first calls are
warm-up and not timed. Imports neither torch nor the training code, so it starts in well under a
second."""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def measure(models_dir, repeats, threads, warmup=20):
    import onnxruntime as ort

    rng = np.random.default_rng(7)
    out = {}
    for side_path in sorted(Path(models_dir).glob("*.json")):
        if side_path.name == "reference.json":
            continue
        sidecar = json.loads(side_path.read_text())
        if sidecar.get("variant") != "fixed":
            continue
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = threads
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        onnx_path = side_path.with_suffix(".onnx")
        session = ort.InferenceSession(str(onnx_path), opts, providers=["CPUExecutionProvider"])
        shape = (1, sidecar["window"], len(sidecar["inputs"]))
        x = (np.tanh(np.cumsum(rng.normal(size=shape), axis=1) * 0.1)).astype(np.float32)
        feed = {"inputs": x}
        for _ in range(warmup):
            session.run(None, feed)
        samples = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            session.run(None, feed)
            samples.append((time.perf_counter() - t0) * 1e6)
        samples.sort()
        rank = lambda q: samples[min(len(samples) - 1, max(0, int(np.ceil(q * len(samples))) - 1))]
        out[onnx_path.name] = {"p50_us": rank(0.5), "p99_us": rank(0.99), "count": len(samples)}
    return out


def main(argv=None):
    p = argparse.ArgumentParser(prog="python3 -m bvip_models.ort_latency", description=__doc__)
    p.add_argument("--models", required=True, help="folder of the ONNX models and sidecars")
    p.add_argument("--repeats", type=int, default=300)
    p.add_argument("--threads", type=int, default=1, help="onnxruntime intra/inter-op threads")
    args = p.parse_args(argv)
    try:
        print(json.dumps({"threads": args.threads, "models": measure(args.models, args.repeats, args.threads)}))
    except ImportError as err:
        print(f"error: {err} (pip install -r onnx/requirements.txt)", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
