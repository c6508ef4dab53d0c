"""Errors the services raise; the app maps them to HTTP status codes."""


class NotFound(LookupError):
    pass


class Conflict(RuntimeError):
    """The request is valid but not in this state (409)."""


class Invalid(ValueError):
    """A value the schema could not check was refused (422), with the field it concerns."""

    def __init__(self, field: str, reason: str, ctx: dict[str, object] | None = None) -> None:
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason
        self.ctx = ctx  # figures behind the refusal (an admission's prediction), in the 422's "ctx"
