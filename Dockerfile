# syntax=docker/dockerfile:1
# rockstudy batch-study service: multi-stage build, small non-root runtime image.

FROM rust:1-bookworm AS builder
WORKDIR /src
# Build dependencies first so source edits do not rebuild them.
COPY Cargo.toml Cargo.lock ./
COPY crates/rockstudy-core/Cargo.toml crates/rockstudy-core/
# (cargo reads every target of the manifest, the bench included, so each gets a stub.)
RUN mkdir -p src benches crates/rockstudy-core/src \
    && echo 'fn main() {}' > src/main.rs && echo 'fn main() {}' > benches/core.rs \
    && touch src/lib.rs crates/rockstudy-core/src/lib.rs && cargo fetch --locked
COPY . .
RUN cargo build --release --locked --bin rockstudy \
    && strip target/release/rockstudy

FROM debian:bookworm-slim AS runtime
RUN apt-get update \
    && apt-get install -y --no-install-recommends ca-certificates \
    && rm -rf /var/lib/apt/lists/* \
    && groupadd --system --gid 10001 rockstudy \
    && useradd --system --uid 10001 --gid rockstudy --home-dir /data --shell /usr/sbin/nologin rockstudy \
    && mkdir -p /data && chown rockstudy:rockstudy /data
COPY --from=builder /src/target/release/rockstudy /usr/local/bin/rockstudy
USER rockstudy:rockstudy
WORKDIR /data
VOLUME ["/data"]
EXPOSE 8080
# Roles: the default CMD is a single-node service on SQLite in /data; for scale-out run
# `serve --db postgres://… --workers 0` (API) or `worker --db postgres://…` (compute, with
# `docker run --no-healthcheck`: workers serve no /healthz). See docs/SERVICE.md.
# Set ROCKSTUDY_TOKEN (or mount a file and set ROCKSTUDY_TOKEN_FILE) at `docker run`:
# the service listens on all interfaces inside the container.
ENV RUST_LOG=info \
    ROCKSTUDY_HEALTHCHECK_ADDR=127.0.0.1:8080
HEALTHCHECK --interval=30s --timeout=5s --start-period=10s --retries=3 \
    CMD ["rockstudy", "healthcheck"]
STOPSIGNAL SIGTERM
ENTRYPOINT ["rockstudy"]
CMD ["serve", "--db", "/data/rockstudy.db", "--addr", "0.0.0.0:8080"]
