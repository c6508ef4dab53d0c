"""What of the control side runs in the web process: the one client that starts, commands and watches it."""
