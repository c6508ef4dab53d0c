"""Services: what the routes call. No HTTP here, and no SQL in the routes."""
