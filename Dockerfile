# radiant in a container: built with the Rust toolchain image, run on slim
# Debian as a non-root user.
#
#   docker build -t radiant .
#   docker run -p 8080:8080 -v radiant-data:/data -e RADIANT_TOKEN=... radiant
#
# It listens on 0.0.0.0 inside, so access tokens are on: pass one with
# RADIANT_TOKEN (or RADIANT_TOKEN_FILE, e.g. a secret under /run/secrets),
# or read the generated one from `docker logs` (it changes on each start).

FROM rust:1.95-slim-bookworm AS build
WORKDIR /src
# .cargo/config.toml sets target-cpu=x86-64-v3, as for every other build.
COPY .cargo .cargo
COPY Cargo.toml Cargo.lock ./
COPY benches benches
COPY scenes scenes
COPY src src
COPY openapi.yaml ./
# The same invocation and features as .ci/run's release build.
RUN cargo build --release --locked \
    && install -m 0755 target/release/radiant /usr/local/bin/radiant

FROM debian:bookworm-slim
RUN groupadd --system --gid 10001 radiant \
    && useradd --system --uid 10001 --gid radiant --home-dir /data --shell /usr/sbin/nologin radiant \
    && mkdir -p /data \
    && chown radiant:radiant /data
COPY --from=build /usr/local/bin/radiant /usr/local/bin/radiant
USER 10001:10001
WORKDIR /data
VOLUME ["/data"]
ENV RADIANT_ADDR=0.0.0.0:8080
EXPOSE 8080
# `radiant healthcheck` asks /healthz on RADIANT_ADDR (0.0.0.0 means
# loopback): no curl in the image.
HEALTHCHECK --interval=30s --timeout=5s --start-period=10s --retries=3 \
    CMD ["radiant", "healthcheck"]
ENTRYPOINT ["radiant"]
CMD ["serve", "--data-dir", "/data"]
