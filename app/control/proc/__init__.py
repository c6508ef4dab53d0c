"""What runs in the control process: its entry (process.py), the loop, the supervisor, the adaptive estimator."""
