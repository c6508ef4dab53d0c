"""What both processes share: the telemetry ring, the command and event kinds, the safety states and limits."""
