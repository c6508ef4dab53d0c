# pamlab with PostgreSQL: PAMLAB_ADMIN_PASSWORD=... POSTGRES_PASSWORD=... docker compose up --build,
# then http://localhost:8000. Neither password has a default: compose refuses to start without them.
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
    cap_add:
      - SYS_NICE
    # the telemetry ring is POSIX shared memory: Docker's default 64 MB /dev/shm is enough, kept explicit
    shm_size: 256m
    ports:
      - "8000:8000"
      - "8080:8080"
    depends_on:
      db:
        condition: service_healthy
    restart: unless-stopped
volumes:
  pgdata:
