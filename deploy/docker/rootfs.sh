#!/usr/bin/env bash
# Stages the bvip image's root filesystem in deploy/docker/rootfs/ (ignored by git): every release
# binary, the shared libraries they load and the dynamic loader (copied from this machine), the ONNX
# models, the default map and the configuration. deploy/docker/Dockerfile.rootfs turns it into an image
# FROM scratch, so a Docker engine that has no images and reaches no registry builds it:
#
#   deploy/docker/rootfs.sh && docker compose up --build --exit-code-from guide
#
# Usage: deploy/docker/rootfs.sh   (BVIP_SKIP_CARGO=1 skips the release build)
set -euo pipefail
cd "$(dirname "$0")/../.."
bins=(bvip bvip-gateway bvip-mapping bvip-planner bvip-predictor bvip-mpc)
if [[ "${BVIP_SKIP_CARGO:-0}" != 1 ]]; then
  cargo build --release --locked --workspace --bins
fi
# Cargo's target directory: CARGO_TARGET_DIR when set (a shared one), else the checkout's own.
release="${CARGO_TARGET_DIR:-target}/release"
for b in "${bins[@]}"; do
  [[ -x "$release/$b" ]] || { echo "rootfs.sh: $release/$b is missing" >&2; exit 1; }
done

stage=deploy/docker/rootfs
rm -rf "$stage"
install -d "$stage/usr/local/bin" "$stage/opt/bvip/onnx" "$stage/opt/bvip/deploy" "$stage/etc"
install -d -m 1777 "$stage/tmp"
# The gateway's state (its e-stop latch), a volume in deploy/robot/: writable by the image's user.
install -d -m 1777 "$stage/var/lib/bvip"
for b in "${bins[@]}"; do
  install -m 0755 "$release/$b" "$stage/usr/local/bin/$b"
done
# The libraries the binaries load (libc, libm, libgcc_s) and the loader, at the paths they are linked to.
libs=$(for b in "${bins[@]}"; do ldd "$release/$b"; done |
  awk '$2 == "=>" && $3 ~ /^\// { print $3 } $1 ~ /^\// { print $1 }' | sort -u)
for lib in $libs; do
  cp -L --parents "$lib" "$stage"
done
cp -r onnx/models "$stage/opt/bvip/onnx/models"
cp -r deploy/maps "$stage/opt/bvip/deploy/maps"
cp deploy/bvip.toml "$stage/opt/bvip/deploy/bvip.toml"
# An unprivileged user, and name lookup through /etc/hosts and Docker's DNS (the service names).
echo 'root:x:0:0:root:/root:/sbin/nologin' >"$stage/etc/passwd"
echo 'bvip:x:10001:10001:bvip:/opt/bvip:/sbin/nologin' >>"$stage/etc/passwd"
printf 'root:x:0:\nbvip:x:10001:\n' >"$stage/etc/group"
echo 'hosts: files dns' >"$stage/etc/nsswitch.conf"
git rev-parse --short HEAD >"$stage/opt/bvip/REVISION" 2>/dev/null || echo unknown >"$stage/opt/bvip/REVISION"
echo "rootfs.sh: $stage ($(du -sh "$stage" | cut -f1): ${bins[*]}, onnx/models, deploy/maps)"
