"""The control side, split by process.

web/ runs in the web process, proc/ in the control process, shared/ in both; drivers/ talk to the arm.
"""
