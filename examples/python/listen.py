#!/usr/bin/env python3
"""Reading the bvip bus from Python: subscribes to `state/human` (the located person) and
`cmd/velocity` (the MPC's command to the robot) with Zenoh's Python API (`eclipse-zenoh`) and decodes
each message with protobuf classes generated from the contract in `proto/` by `grpcio-tools`.

    pip install eclipse-zenoh==1.10.2 grpcio-tools==1.86.0
    bvip up --port 7447 &                 # or any running system: docker compose, robot + laptop
    python examples/python/listen.py --connect tcp/127.0.0.1:7447

One JSON line per message on stdout: {"topic", "received_utc_ns", "message"}. Every key is
`bvip/<robot_id>/<topic>` and every payload one `bvip.v1` protobuf message; the catalog (which topic
carries which message) is `bvip topics` or services/bus/src/keys.rs. The numbers of a simulated run
are simulated.
"""

import argparse
import importlib
import json
import queue
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import zenoh
from google.protobuf.json_format import MessageToDict
from google.protobuf.message import DecodeError

ROOT = Path(__file__).resolve().parents[2]

# The topics this example reads and the contract message each carries.
TOPICS = {"state/human": ("state_pb2", "HumanState"), "cmd/velocity": ("command_pb2", "VelocityCommand")}


def generate_classes(proto_dir: Path, out_dir: Path):
    """Generates the Python protobuf classes of every contract file into `out_dir` (protoc bundled by
    grpcio-tools: no system protoc) and makes them importable as `bvip.v1.*_pb2`."""
    files = sorted(str(p.relative_to(proto_dir)) for p in (proto_dir / "bvip" / "v1").glob("*.proto"))
    if not files:
        raise SystemExit(f"no .proto files under {proto_dir / 'bvip' / 'v1'}")
    done = subprocess.run(
        [sys.executable, "-m", "grpc_tools.protoc", f"-I{proto_dir}", f"--python_out={out_dir}", *files],
        capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"protoc failed on {proto_dir}: {done.stderr.strip()}")
    sys.path.insert(0, str(out_dir))
    return {topic: getattr(importlib.import_module(f"bvip.v1.{module}"), name)
            for topic, (module, name) in TOPICS.items()}


def open_session(config, endpoint, wait_s):
    """A Zenoh session on the router at `endpoint`, retried for `wait_s` while it comes up."""
    deadline = time.monotonic() + wait_s
    while True:
        try:
            return zenoh.open(config)
        except zenoh.ZError as e:
            if time.monotonic() >= deadline:
                raise SystemExit(f"cannot reach the router at {endpoint}: {e}")
            time.sleep(0.5)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447", help="the router's endpoint")
    parser.add_argument("--robot", default="guide1", help="the robot_id chunk of the keys")
    parser.add_argument("--proto", type=Path, default=ROOT / "proto", help="the contract's folder")
    parser.add_argument("--count", type=int, default=0,
                        help="stop after this many messages of each topic (0: never)")
    parser.add_argument("--wait", type=float, default=10.0,
                        help="how long to keep trying to reach the router, s")
    parser.add_argument("--duration", type=float, default=0.0, help="stop after this many s (0: never)")
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="bvip-proto-") as out:
        classes = generate_classes(args.proto, Path(out))
        config = zenoh.Config()
        config.insert_json5("mode", '"client"')
        config.insert_json5("connect/endpoints", json.dumps([args.connect]))
        # Only the router named: no multicast discovery of other systems on the network.
        config.insert_json5("scouting/multicast/enabled", "false")
        received = queue.Queue()
        with open_session(config, args.connect, args.wait) as session:
            subscribers = [
                session.declare_subscriber(f"bvip/{args.robot}/{topic}",
                                           lambda sample, topic=topic: received.put((topic, sample)))
                for topic in TOPICS
            ]
            deadline = time.monotonic() + args.duration if args.duration > 0 else None
            seen = {topic: 0 for topic in TOPICS}
            while args.count <= 0 or min(seen.values()) < args.count:
                timeout = None if deadline is None else deadline - time.monotonic()
                if timeout is not None and timeout <= 0:
                    break
                try:
                    topic, sample = received.get(timeout=timeout)
                except queue.Empty:
                    break
                if 0 < args.count <= seen[topic]:
                    continue
                try:
                    message = classes[topic].FromString(sample.payload.to_bytes())
                except DecodeError as e:
                    print(f"skipped a {topic} payload that is not a {classes[topic].__name__}: {e}",
                          file=sys.stderr)
                    continue
                line = {"topic": topic, "received_utc_ns": time.time_ns(),
                        "message": MessageToDict(message, preserving_proto_field_name=True)}
                print(json.dumps(line), flush=True)
                seen[topic] += 1
            for s in subscribers:
                s.undeclare()
    return 0


if __name__ == "__main__":
    sys.exit(main())
