"""A borrowed pointer to an array's data, for the innermost compiled loops.

numba counts references to an array each time a function it inlines receives it, and where the inlined
code branches, it cannot prune the counts: the plant's Runge-Kutta step paid a dozen atomic increments
and decrements a tick for its parameter vector. A raw pointer is not counted. It is borrowed: it is
valid only while the array it came from is alive, so it never leaves the function that took it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

# how a borrowed pointer is annotated: it is indexed and assigned like the 1-d float array it came from
Borrowed = Any


@intrinsic
def _data_pointer(typingctx, array):  # type: ignore[no-untyped-def]
    if not isinstance(array, types.Array) or array.ndim != 1 or array.layout != "C":
        return None

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return cgutils.create_struct_proxy(signature.args[0])(context, builder, value=args[0]).data

    return types.CPointer(array.dtype)(array), codegen


# the data pointer of a C-contiguous 1-d array (indexable as p[i], not counted); typed here for mypy,
# which sees the intrinsic's (typing context, array) form rather than the call compiled code makes
data_pointer: Callable[[np.ndarray], Borrowed] = _data_pointer  # type: ignore[assignment]
