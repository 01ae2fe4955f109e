#!/usr/bin/env bash
# Builds the bvip image (every binary, the ONNX models, the default map) on a machine whose Docker engine
# has no images and reaches no registry: deploy/docker/rootfs.sh stages the root filesystem from this
# machine's release build, and deploy/docker/Dockerfile.rootfs copies it into an image FROM scratch —
# the same build `docker compose up --build` runs. With a registry, deploy/docker/Dockerfile builds the
# image the ordinary way (`docker build -f deploy/docker/Dockerfile -t bvip:local .`).
#
# Usage: deploy/docker/build-image.sh [TAG]   (default bvip:local; BVIP_SKIP_CARGO=1 skips the build)
set -euo pipefail
cd "$(dirname "$0")/../.."
tag=${1:-bvip:local}
deploy/docker/rootfs.sh
docker build --quiet -f deploy/docker/Dockerfile.rootfs -t "$tag" \
  --label "org.opencontainers.image.revision=$(cat deploy/docker/rootfs/opt/bvip/REVISION)" \
  deploy/docker >/dev/null
echo "build-image: $tag"
