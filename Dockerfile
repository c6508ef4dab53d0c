# pamlab in a container: Debian's Python image, Node and npm from Debian's own packages (scripts/setup.sh
# needs both), an unprivileged user, a health check on /api/health. Used by docker-compose.yml.
FROM python:3.11-slim-bookworm

# npm for the panel's front-end package; curl for the health check
RUN apt-get update \
    && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends nodejs npm curl \
    && rm -rf /var/lib/apt/lists/*

RUN useradd --create-home --uid 1000 pamlab
WORKDIR /srv/pamlab
COPY --chown=pamlab:pamlab . .
USER pamlab

# the same set-up as on a developer's machine: .venv with pamlab, static/node_modules with uPlot
RUN bash scripts/setup.sh

ENV PAMLAB_HOST=0.0.0.0 \
    PAMLAB_PORT=8000 \
    PAMLAB_VISER_PORT=8080 \
    NUMBA_CACHE_DIR=/home/pamlab/.cache/pamlab/numba
EXPOSE 8000

# 503 while a part the service needs (database, control process, recorder) is down
HEALTHCHECK --interval=10s --timeout=3s --start-period=90s --retries=3 \
    CMD curl -fsS http://127.0.0.1:8000/api/health || exit 1

CMD [".venv/bin/pamlab", "serve"]
