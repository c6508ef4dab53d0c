"""Pydantic models at the boundary (CLI and HTTP), each with its conversion to the pamcore types."""
