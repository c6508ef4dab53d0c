"""The run database: SQLAlchemy 2 models, engine and Alembic migrations (migrations/)."""
