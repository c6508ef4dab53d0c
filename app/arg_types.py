"""Argument types that refuse bad input, for every command-line parser (app/cli/, app/tuning/cli.py).

It imports nothing but the standard library, so a parser that uses it loads no kernel."""

from __future__ import annotations

import argparse
import math


def finite(text: str) -> float:
    """A finite number; NaN, infinity and non-numbers are refused with the text given."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not finite")
    return value
