"""What runs in the control process: its entry (process.py), the loop built up by job (state.py: state and
record; sensing.py: the driver read; handlers.py: the commands; loop.py: the tick), what the arm tracks
(reference.py), the supervisor, and the payload adaptation (adaptive.py)."""
