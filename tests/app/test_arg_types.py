"""app/arg_types.py: the number type every parser uses."""

import argparse

import pytest

from app.arg_types import finite


@pytest.mark.parametrize("text", ["nan", "inf", "-inf", "1e400", "", "one", "1,5"])
def test_a_number_that_is_not_finite_or_not_a_number_is_refused_with_its_text(text):
    with pytest.raises(argparse.ArgumentTypeError, match=repr(text).replace("(", r"\(")):
        finite(text)


@pytest.mark.parametrize(("text", "value"), [("0", 0.0), ("-2.5", -2.5), ("1e-3", 1e-3), (" 7 ", 7.0)])
def test_a_finite_number_is_read_exactly(text, value):
    assert finite(text) == value
