"""Full-window latency of every fixed model under onnxruntime, for the Rust `predictor` benchmark's
same-run comparison.

- `python3 -m bvip_models.ort_latency --models DIR [--repeats N] [--threads 1]` prints one JSON object
  {"threads", "models": {model file: {"p50_us", "p99_us", "count"}}}.
- `python3 -m bvip_models.ort_latency --models DIR --serve` answers requests, one JSON line each on
  stdin, `{"model": "hmp_tcn.onnx", "repeats": 300}`, with one JSON line on stdout: the model's
  `{"samples_us": [...]}` or `{"error": "..."}`. The benchmark uses it to interleave onnxruntime's
  calls with tract's, round by round, so that both see the machine at the same moments.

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


class Sessions:
    """One onnxruntime session per fixed model of a folder, with its input, made on first use."""

    def __init__(self, models_dir, threads, warmup=20):
        self.models_dir = Path(models_dir)
        self.threads = threads
        self.warmup = warmup
        self.rng = np.random.default_rng(7)
        self.open = {}

    def fixed_models(self):
        """File names of the folder's fixed-window models, sorted."""
        names = []
        for side_path in sorted(self.models_dir.glob("*.json")):
            if side_path.name == "reference.json":
                continue
            if json.loads(side_path.read_text()).get("variant") == "fixed":
                names.append(side_path.with_suffix(".onnx").name)
        return names

    def session(self, name):
        if name not in self.open:
            import onnxruntime as ort

            onnx_path = self.models_dir / name
            side_path = onnx_path.with_suffix(".json")
            for path in (onnx_path, side_path):
                if not path.is_file():
                    raise FileNotFoundError(f"{path}: no such file (model {name})")
            sidecar = json.loads(side_path.read_text())
            opts = ort.SessionOptions()
            opts.intra_op_num_threads = self.threads
            opts.inter_op_num_threads = self.threads
            opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
            session = ort.InferenceSession(str(onnx_path), opts, providers=["CPUExecutionProvider"])
            shape = (1, sidecar["window"], len(sidecar["inputs"]))
            x = (np.tanh(np.cumsum(self.rng.normal(size=shape), axis=1) * 0.1)).astype(np.float32)
            feed = {"inputs": x}
            for _ in range(self.warmup):
                session.run(None, feed)
            self.open[name] = (session, feed)
        return self.open[name]

    def samples_us(self, name, repeats):
        """`repeats` timed full-window calls of model file `name`, µs each."""
        session, feed = self.session(name)
        samples = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            session.run(None, feed)
            samples.append((time.perf_counter() - t0) * 1e6)
        return samples


def rank(samples, q):
    """The q-quantile of `samples` by rank (the Rust benchmarks' definition)."""
    s = sorted(samples)
    return s[min(len(s) - 1, max(0, int(np.ceil(q * len(s))) - 1))]


def measure(models_dir, repeats, threads):
    sessions = Sessions(models_dir, threads)
    out = {}
    for name in sessions.fixed_models():
        samples = sessions.samples_us(name, repeats)
        out[name] = {"p50_us": rank(samples, 0.5), "p99_us": rank(samples, 0.99), "count": len(samples)}
    return out


def serve(models_dir, threads, stdin=sys.stdin, stdout=sys.stdout):
    """Answers one JSON request per line until stdin closes; a bad request gets an error line."""
    sessions = Sessions(models_dir, threads)
    for line in stdin:
        if not line.strip():
            continue
        try:
            request = json.loads(line)
            name, repeats = request["model"], int(request["repeats"])
            if repeats < 1:
                raise ValueError(f"repeats {repeats} must be at least 1")
            reply = {"samples_us": sessions.samples_us(name, repeats)}
        except Exception as err:  # the reply names it; the server keeps serving
            reply = {"error": f"{type(err).__name__}: {err}"}
        stdout.write(json.dumps(reply) + "\n")
        stdout.flush()


def main(argv=None):
    p = argparse.ArgumentParser(prog="python3 -m bvip_models.ort_latency", description=__doc__)
    p.add_argument("--models", required=True, help="folder of the ONNX models and sidecars")
    p.add_argument("--repeats", type=int, default=300)
    p.add_argument("--threads", type=int, default=1, help="onnxruntime intra/inter-op threads")
    p.add_argument("--serve", action="store_true", help="answer timing requests on stdin (see above)")
    args = p.parse_args(argv)
    try:
        import onnxruntime  # noqa: F401  (fail early, with the fix, when it is missing)
    except ImportError as err:
        print(f"error: {err} (pip install -r onnx/requirements.txt)", file=sys.stderr)
        return 2
    if args.serve:
        serve(args.models, args.threads)
        return 0
    print(json.dumps({"threads": args.threads, "models": measure(args.models, args.repeats, args.threads)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
