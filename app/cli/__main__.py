"""`python -m app.cli`: the `pamlab` command (app/cli/__init__.py)."""

from app.cli import main

main()
