#!/usr/bin/env python3
"""Keeps a cached target directory fresh across clones.

Cargo decides that a path crate must be rebuilt when one of its files is newer than the crate's last
build. A fresh clone gives every file a new mtime, so every workspace crate is rebuilt although most
are unchanged. This script records, after a CI run, each tracked file's blob id and the mtime it had
during that run's builds (`record`); before the next run's builds (`restore`), a file whose content is
the same gets that mtime back, so Cargo rebuilds only what changed.

Restoring is safe only if nothing else built into the target directory after the recorded run: a
build of other content with the same files' names would look fresh. So `restore` does nothing when
any fingerprint in the target directory is newer than the record, and nothing for a file modified in
the working tree.
"""

import json
import os
import subprocess
import sys
import time


def tracked():
    """Tracked, unmodified regular files: path -> blob id."""
    listing = subprocess.run(
        ["git", "ls-files", "-s", "-z"], capture_output=True, check=True
    ).stdout
    modified = set(
        subprocess.run(
            ["git", "ls-files", "-m", "-z"], capture_output=True, check=True
        ).stdout.split(b"\0")
    )
    files = {}
    for entry in listing.split(b"\0"):
        if not entry:
            continue
        meta, path = entry.split(b"\t", 1)
        mode, blob, _stage = meta.split()
        # Symlinks (120000) and submodules (160000) are not Cargo inputs by mtime.
        if mode in (b"100644", b"100755") and path not in modified:
            files[path.decode()] = blob.decode()
    return files


def newer_fingerprint(target, since_ns):
    """The first fingerprint file under `target` written after `since_ns`, or None."""
    for profile in ("release", "debug"):
        root = os.path.join(target, profile, ".fingerprint")
        if not os.path.isdir(root):
            continue
        for unit in os.scandir(root):
            if not unit.is_dir():
                continue
            for f in os.scandir(unit.path):
                if f.stat().st_mtime_ns > since_ns:
                    return f.path
    return None


def record(manifest):
    files = {
        path: [blob, os.stat(path).st_mtime_ns]
        for path, blob in tracked().items()
        if os.path.isfile(path)
    }
    tmp = manifest + ".tmp"
    with open(tmp, "w") as out:
        json.dump({"recorded_ns": time.time_ns(), "files": files}, out)
    os.replace(tmp, manifest)
    print(f"mtimes: recorded {len(files)} files in {manifest}")


def restore(manifest, target):
    try:
        with open(manifest) as f:
            record = json.load(f)
    except FileNotFoundError:
        print("mtimes: no record yet, every workspace crate builds")
        return
    except (OSError, ValueError) as e:
        print(f"mtimes: unreadable record {manifest} ({e}), every workspace crate builds")
        return
    newer = newer_fingerprint(target, record["recorded_ns"])
    if newer:
        print(f"mtimes: {newer} was built after the record, so the record may not match the build: "
              "every workspace crate builds")
        return
    old = record["files"]
    current = tracked()
    restored = 0
    for path, blob in current.items():
        seen = old.get(path)
        if seen and seen[0] == blob and os.path.isfile(path):
            os.utime(path, ns=(seen[1], seen[1]))
            restored += 1
    print(f"mtimes: {restored} of {len(current)} tracked files unchanged since the cached build; "
          f"{len(current) - restored} new or changed")


def main():
    if len(sys.argv) == 3 and sys.argv[1] == "record":
        record(sys.argv[2])
    elif len(sys.argv) == 4 and sys.argv[1] == "restore":
        restore(sys.argv[2], sys.argv[3])
    else:
        sys.exit("usage: mtimes.py record MANIFEST | restore MANIFEST TARGET_DIR")


if __name__ == "__main__":
    main()
