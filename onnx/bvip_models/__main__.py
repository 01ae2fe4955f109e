"""`python -m bvip_models {train,export,evaluate,reference,reexport}`: the model pipeline's commands (see onnx/README.md)."""

import argparse
import sys

import torch

from . import data, pipeline, spec
from .reexport import ReexportError


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m bvip_models", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    t = sub.add_parser("train", help="K-fold cross-validation by volunteer, then the final model")
    t.add_argument("--task", choices=list(spec.TASKS), required=True)
    t.add_argument("--dataset", required=True, help="folder written by `bvip sim dataset`")
    t.add_argument("--arch", default="all", help="comma-separated architectures, or all")
    t.add_argument("--folds", type=int, default=pipeline.DEFAULT_FOLDS)
    t.add_argument("--seed", type=int, default=1)
    t.add_argument("--runs", default="runs", help="where trained models and fold scores go")

    e = sub.add_parser("export", help="ONNX files and JSON sidecars of the trained models")
    e.add_argument("--task", choices=list(spec.TASKS), required=True)
    e.add_argument("--runs", default="runs")
    e.add_argument("--heldout", required=True, help="held-out dataset scored into each sidecar")
    e.add_argument("--out", default="models")
    e.add_argument("--stride", type=int, default=pipeline.HELDOUT_STRIDE, help="score every n-th held-out target")

    v = sub.add_parser("evaluate", help="score the exported models afresh, check sidecars, write reports")
    v.add_argument("--task", choices=list(spec.TASKS), required=True)
    v.add_argument("--dataset", required=True, help="the cross-validation dataset (for the reference row)")
    v.add_argument("--heldout", required=True)
    v.add_argument("--models", default="models")
    v.add_argument("--results", default="results")

    r = sub.add_parser("reference", help="onnxruntime outputs on fixed inputs for every model (for the Rust parity test)")
    r.add_argument("--models", default="models")

    x = sub.add_parser("reexport", help="export the committed TCN window models again from their own weights (checked against the old files)")
    x.add_argument("--models", default="models", help="folder of the committed models (each TCN's stream file gives the weights)")
    x.add_argument("--task", choices=["hmp", "rdm", "all"], default="all", help="which task's TCN to re-export")

    p.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    try:
        if args.command == "train":
            archs = spec.ARCHITECTURES[args.task] if args.arch == "all" else tuple(args.arch.split(","))
            bad = [a for a in archs if a not in spec.ARCHITECTURES[args.task]]
            if bad:
                p.error(f"--arch {bad} not among {spec.ARCHITECTURES[args.task]}")
            pipeline.train_all(args.task, args.dataset, archs, args.folds, args.seed, args.runs)
        elif args.command == "reference":
            from . import reference

            print(reference.write(args.models))
        elif args.command == "reexport":
            import numpy as np

            from . import reexport

            rng = np.random.default_rng(2026)
            for task in ("hmp", "rdm") if args.task == "all" else (args.task,):
                for path, diff in reexport.reexport(args.models, task, rng):
                    print(f"{path}: re-exported, outputs within {diff:.2g} of the old file")
            print("now run: python -m bvip_models reference --models " + args.models)
        elif args.command == "export":
            for path in pipeline.export_all(args.task, args.runs, args.heldout, args.out, args.stride):
                print(path)
        else:
            mismatches = pipeline.evaluate_all(args.task, args.dataset, args.heldout, args.models, args.results)
            for m in mismatches:
                print(m, file=sys.stderr)
            if mismatches:
                return 1
            print(f"{args.results}/{args.task}.md")
    except (data.DatasetError, ReexportError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
