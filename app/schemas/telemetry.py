"""Telemetry at the boundary: the loop's SI fields and the names, with units, clients see."""

from __future__ import annotations

import math

DEG = 180.0 / math.pi

# (ring field, boundary name, scale from SI)
UNITS = (
    ("theta_d", "angle_desired_deg", DEG),
    ("theta", "angle_deg", DEG),
    ("omega_d", "rate_desired_deg_s", DEG),
    ("pressure", "pressure_kpa", 1e-3),
    ("pressure_d", "pressure_desired_kpa", 1e-3),
    ("u", "u_v", 1.0),
    ("u_ff", "u_feedforward_v", 1.0),
    ("u_fb", "u_feedback_v", 1.0),
    ("p_term", "p_term_v", 1.0),
    ("i_term", "i_term_v", 1.0),
    ("d_term", "d_term_v", 1.0),
    ("payload_kg", "payload_kg", 1.0),
    ("payload_model_kg", "payload_model_kg", 1.0),
    ("payload_estimate_kg", "payload_estimate_kg", 1.0),
    ("payload_estimate_sigma_kg", "payload_estimate_sigma_kg", 1.0),
    ("payload_estimate_confidence", "payload_estimate_confidence", 1.0),
    ("period_error", "period_error_ms", 1e3),
    ("exec_time", "exec_time_ms", 1e3),
)
