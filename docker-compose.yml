# pamlab with PostgreSQL. The service itself (pamlab serve) arrives with the service issue; until then
# the app container runs the simulation study. Docker is not available on the development machines.
services:
  db:
    image: postgres:15
    environment:
      POSTGRES_USER: pamlab
      POSTGRES_PASSWORD: pamlab
      POSTGRES_DB: pamlab
    volumes:
      - pgdata:/var/lib/postgresql/data
  app:
    image: python:3.11-slim
    working_dir: /srv/pamlab
    volumes:
      - .:/srv/pamlab
    environment:
      PAMLAB_DATABASE_URL: postgresql+psycopg://pamlab:pamlab@db:5432/pamlab
    command: bash scripts/run.sh
    depends_on:
      - db
volumes:
  pgdata:
