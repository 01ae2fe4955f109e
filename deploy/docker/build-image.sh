#!/usr/bin/env bash
# Builds the bvip image (every binary, the ONNX models, the default map) on a machine whose Docker engine
# has no images and reaches no registry: the release binaries, the shared libraries they load and the
# dynamic loader are copied from this machine into a root filesystem, which `docker import` turns into an
# image. With a registry, deploy/docker/Dockerfile builds the same image the ordinary way.
#
# Usage: deploy/docker/build-image.sh [TAG]   (default bvip:local; BVIP_SKIP_CARGO=1 skips the build)
set -euo pipefail
cd "$(dirname "$0")/../.."
tag=${1:-bvip:local}
bins=(bvip bvip-gateway bvip-mapping bvip-planner bvip-predictor bvip-mpc)
if [[ "${BVIP_SKIP_CARGO:-0}" != 1 ]]; then
  cargo build --release --locked --workspace --bins
fi
# Cargo's target directory: CARGO_TARGET_DIR when set (a shared one), else the checkout's own.
release="${CARGO_TARGET_DIR:-target}/release"
for b in "${bins[@]}"; do
  [[ -x "$release/$b" ]] || { echo "build-image: $release/$b is missing" >&2; exit 1; }
done

stage=$(mktemp -d)
trap 'rm -rf "$stage"' EXIT
install -d "$stage/usr/local/bin" "$stage/opt/bvip/onnx" "$stage/opt/bvip/deploy" "$stage/etc"
install -d -m 1777 "$stage/tmp"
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

tar --numeric-owner --owner=0 --group=0 -C "$stage" -cf - . |
  docker import \
    --change 'ENV PATH=/usr/local/bin' \
    --change 'ENV RUST_LOG=info' \
    --change 'WORKDIR /opt/bvip' \
    --change 'USER 10001:10001' \
    --change 'CMD ["bvip", "--help"]' \
    --message "bvip $(git rev-parse --short HEAD 2>/dev/null || echo unknown)" \
    - "$tag" >/dev/null
echo "build-image: $tag ($(du -sh "$stage" | cut -f1) root filesystem: ${bins[*]}, onnx/models, deploy/maps)"
