# pamlab with PostgreSQL: PAMLAB_ADMIN_PASSWORD=... POSTGRES_PASSWORD=... docker compose up --build,
# then http://localhost:8000. Neither password has a default: compose refuses to start without them.
# The port is published on the host's loopback only; to reach it from other machines put a TLS-terminating
# reverse proxy in front (or give uvicorn a certificate: PAMLAB_SSL_CERTFILE / PAMLAB_SSL_KEYFILE).
services:
  db:
    image: postgres:15
    environment:
      POSTGRES_USER: pamlab
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}
      POSTGRES_DB: pamlab
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U pamlab -d pamlab"]
      interval: 2s
      retries: 30
  app:
    build: .
    environment:
      PAMLAB_DATABASE_URL: postgresql+psycopg://pamlab:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}@db:5432/pamlab
      PAMLAB_ADMIN_PASSWORD: ${PAMLAB_ADMIN_PASSWORD:?set PAMLAB_ADMIN_PASSWORD}
      # SCHED_FIFO needs CAP_SYS_NICE (below); the loop runs without it, with more jitter
      PAMLAB_REALTIME: "true"
      # inside the container pamlab must listen on 0.0.0.0 for the published port; what reaches it is the
      # host's loopback (below) or the proxy in front, which ends TLS
      PAMLAB_BEHIND_PROXY: "1"
    cap_add:
      - SYS_NICE
    # the telemetry ring is POSIX shared memory: Docker's default 64 MB /dev/shm is enough, kept explicit
    shm_size: 256m
    ports:
      - "127.0.0.1:8000:8000"  # the 3D view is served through it, at /view3d/
    depends_on:
      db:
        condition: service_healthy
    restart: unless-stopped
volumes:
  pgdata:
