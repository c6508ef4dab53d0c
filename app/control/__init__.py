"""The control process (loop, supervisor, drivers) and the one client the web process reaches it by."""
