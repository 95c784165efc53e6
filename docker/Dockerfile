# syntax=docker/dockerfile:1
# Fovea container: multi-stage build, small runtime image, non-root user.
# Build from the repository root:  docker build -f docker/Dockerfile -t fovea .
FROM rust:1.95-slim-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY src ./src
COPY api ./api
COPY benches ./benches
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target-cache \
    CARGO_TARGET_DIR=/src/target-cache cargo build --release --locked --bin fovea \
    && install -D -s /src/target-cache/release/fovea /out/fovea

# The service fetches nothing (no TLS roots needed) and probes itself (`fovea health`): no
# packages on top of the base image.
FROM debian:bookworm-slim
RUN useradd --system --uid 10001 --no-create-home --shell /usr/sbin/nologin fovea
COPY --from=build /out/fovea /usr/local/bin/fovea
USER 10001:10001
ENV FOVEA_ADDR=0.0.0.0:8080 \
    FOVEA_LOG_FORMAT=json
EXPOSE 8080
# `fovea health` GETs /healthz on FOVEA_ADDR's port over loopback: exit 0 on a 200, else 1.
HEALTHCHECK --interval=10s --timeout=3s --start-period=5s --retries=3 \
    CMD ["/usr/local/bin/fovea", "health"]
STOPSIGNAL SIGTERM
ENTRYPOINT ["/usr/local/bin/fovea"]
CMD ["serve"]
