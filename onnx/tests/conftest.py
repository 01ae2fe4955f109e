"""Fixtures: tiny datasets made by the project's own simulator (`bvip sim dataset`)."""

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def bvip_binary():
    """The bvip CLI: $BVIP_BIN, else the workspace's release or debug build. The README's test command
    builds it before these tests run; a missing binary is an error, not a skip."""
    env = os.environ.get("BVIP_BIN")
    if env:
        return Path(env).resolve()
    # Cargo's target directory: CARGO_TARGET_DIR when set (relative to the workspace), else target/.
    target = ROOT / os.environ.get("CARGO_TARGET_DIR", "target")
    for profile in ("release", "debug"):
        p = target / profile / "bvip"
        if p.exists():
            return p
    found = shutil.which("bvip")
    if found:
        return Path(found)
    raise RuntimeError("no bvip binary: run `cargo build --release --locked --workspace --bins` first, or set BVIP_BIN")


def make_dataset(out, protocol, people, minutes, seed=1, held_out=False):
    cmd = [str(bvip_binary()), "sim", "dataset", "--protocol", protocol, "--people", str(people),
           "--minutes", str(minutes), "--out", str(out), "--seed", str(seed)]
    if held_out:
        cmd.append("--held-out")
    # BVIP_* variables are the binary's configuration overrides: BVIP_BIN names the binary, not a table.
    env = {k: v for k, v in os.environ.items() if k != "BVIP_BIN"}
    done = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({done.returncode}): {done.stderr}")
    return out


@pytest.fixture(scope="session")
def hmp_dir(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("hmp"), "hmp", 4, 0.6)


@pytest.fixture(scope="session")
def rdm_dir(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("rdm"), "rdm", 4, 0.6)
