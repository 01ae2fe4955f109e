"""A `bvip up --record` recording read by the MCAP project's own Python readers (`mcap`,
`mcap-protobuf-support`): no code of this project decodes it. Run by onnx/test.sh, in the project's
Python environment (onnx/requirements.txt)."""

import os
import shutil
import subprocess
from collections import defaultdict
from pathlib import Path

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

ROOT = Path(__file__).resolve().parents[2]

# Every topic a guided run publishes (the catalog less the e-stop, which nobody sends here).
RUN_TOPICS = {
    "state/robot/odom", "state/robot", "state/human", "state/leash", "sensor/scan", "sensor/torso",
    "map", "goal", "plan/path", "plan/waypoints", "forecast/human", "forecast/robot",
    "cmd/velocity", "cmd/leash", "status/gateway", "status/mpc", "status/guide",
    "heartbeat/gateway", "heartbeat/mapping", "heartbeat/planner", "heartbeat/predictor",
    "heartbeat/mpc", "sim/truth/robot", "sim/truth/human", "sim/status",
}


def bvip_binary():
    """$BVIP_BIN, else the workspace's release build (the README's test command builds it first)."""
    env = os.environ.get("BVIP_BIN")
    if env:
        return Path(env).resolve()
    target = ROOT / os.environ.get("CARGO_TARGET_DIR", "target")
    for p in (target / "release" / "bvip", Path(shutil.which("bvip") or "/nonexistent")):
        if p.exists():
            return p
    raise RuntimeError("no bvip binary: run `cargo build --release --locked --workspace --bins` first")


def test_a_bvip_up_recording_decodes_with_the_mcap_projects_readers(tmp_path):
    recording = tmp_path / "run.mcap"
    env = {k: v for k, v in os.environ.items() if k != "BVIP_BIN"}
    done = subprocess.run(
        [str(bvip_binary()), "up", "--record", str(recording), "--log-dir", str(tmp_path / "logs"),
         "--models", str(ROOT / "onnx" / "models"), "--timeout", "120"],
        capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]

    last_log = defaultdict(int)
    counts = defaultdict(int)
    with open(recording, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            topic = channel.topic.split("/", 2)[2]
            assert schema.encoding == "protobuf" and schema.name.startswith("bvip.v1."), schema.name
            assert type(decoded).DESCRIPTOR.full_name == schema.name
            # On the wall clock (UTC, after 2017), not a host's monotonic one (its uptime).
            assert message.log_time > 1_500_000_000 * 10**9, f"{topic}: log time {message.log_time}"
            assert message.log_time >= last_log[topic], f"{topic}: log time went back"
            last_log[topic] = message.log_time
            counts[topic] += 1
    missing = RUN_TOPICS - set(counts)
    assert not missing, f"not in the recording: {sorted(missing)}"
    size_mb = recording.stat().st_size / 1e6
    print(f"recording (simulated run): {sum(counts.values())} messages on {len(counts)} keys, "
          f"{size_mb:.1f} MB")
