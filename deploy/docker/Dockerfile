# The ordinary build, for a machine that reaches a registry:
#   docker build -f deploy/docker/Dockerfile -t bvip:local .
# Without a registry, Dockerfile.rootfs builds the same image FROM scratch (docker compose up --build,
# after deploy/docker/rootfs.sh; or deploy/docker/build-image.sh).
FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked --workspace --bins

FROM debian:bookworm-slim
RUN useradd --uid 10001 --home-dir /opt/bvip --shell /sbin/nologin bvip
COPY --from=build /src/target/release/bvip /src/target/release/bvip-gateway \
     /src/target/release/bvip-mapping /src/target/release/bvip-planner \
     /src/target/release/bvip-predictor /src/target/release/bvip-mpc /usr/local/bin/
COPY onnx/models /opt/bvip/onnx/models
COPY deploy/maps /opt/bvip/deploy/maps
COPY deploy/bvip.toml /opt/bvip/deploy/bvip.toml
ENV RUST_LOG=info
WORKDIR /opt/bvip
USER 10001:10001
CMD ["bvip", "--help"]
