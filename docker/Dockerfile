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

FROM debian:bookworm-slim
RUN apt-get update && apt-get install -y --no-install-recommends ca-certificates curl \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --uid 10001 --no-create-home --shell /usr/sbin/nologin fovea
COPY --from=build /out/fovea /usr/local/bin/fovea
USER 10001:10001
ENV FOVEA_ADDR=0.0.0.0:8080 \
    FOVEA_LOG_FORMAT=json
EXPOSE 8080
HEALTHCHECK --interval=10s --timeout=3s --start-period=5s --retries=3 \
    CMD curl -fsS http://127.0.0.1:8080/healthz || exit 1
STOPSIGNAL SIGTERM
ENTRYPOINT ["/usr/local/bin/fovea"]
CMD ["serve"]
