# pamlab with PostgreSQL: docker compose up, then http://localhost:8000
services:
  db:
    image: postgres:15
    environment:
      POSTGRES_USER: pamlab
      POSTGRES_PASSWORD: pamlab
      POSTGRES_DB: pamlab
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U pamlab"]
      interval: 2s
      retries: 30
  app:
    image: python:3.11-slim
    working_dir: /srv/pamlab
    volumes:
      - .:/srv/pamlab
    environment:
      PAMLAB_DATABASE_URL: postgresql+psycopg://pamlab:pamlab@db:5432/pamlab
      PAMLAB_HOST: 0.0.0.0
      PAMLAB_ADMIN_PASSWORD: ${PAMLAB_ADMIN_PASSWORD:-change-me-now}
    command: bash scripts/run.sh serve
    ports:
      - "8000:8000"
      - "8080:8080"
    depends_on:
      db:
        condition: service_healthy
volumes:
  pgdata:
