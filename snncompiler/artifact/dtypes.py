"""Array dtypes of a build: each table in the narrowest integer type that holds its values.

The writer picks, for every ``.npy`` array, the first type of :data:`INTEGER_DTYPES` whose
range :math:`[\\min_T, \\max_T]` holds the array's :math:`[\\min, \\max]` and records it in the
manifest (``Manifest.arrays``); the reader refuses an array whose stored type is not the
declared one, so a table whose values exceed its declared type (a rewritten file carrying a
wider type) never reaches the simulators. Loaded tables are widened to ``int64`` for
arithmetic.
"""

from __future__ import annotations

import numpy as np

from snncompiler.artifact.format import IntegerDType

#: Candidate storage types, narrowest first (ties: unsigned before signed).
INTEGER_DTYPES: tuple[IntegerDType, ...] = ("uint8", "int8", "uint16", "int16", "uint32", "int32",
                                            "int64")


def narrowest_dtype(values: np.ndarray) -> IntegerDType:
    """The first of :data:`INTEGER_DTYPES` whose range holds every value (``uint8`` if empty).

    Raises
    ------
    TypeError
        When ``values`` is not an integer array (an internal error: tables are integers).
    """
    values = np.asarray(values)
    if values.dtype.kind not in "iu":
        raise TypeError(f"tables are integer arrays, got {values.dtype}")
    if values.size == 0:
        return INTEGER_DTYPES[0]
    lo, hi = int(values.min()), int(values.max())
    for name in INTEGER_DTYPES:
        info = np.iinfo(name)
        if info.min <= lo and hi <= info.max:
            return name
    raise TypeError(f"values {lo}..{hi} exceed int64")


def dtype_problem(name: str, array: np.ndarray, declared: str | None) -> str | None:
    """Why ``array`` read from ``name`` does not match its declared type (None if it does)."""
    if declared is None:
        return f"{name}: the manifest declares no dtype for it"
    if array.dtype != np.dtype(declared):
        return (f"{name}: stored as {array.dtype}, the manifest declares {declared} (values "
                f"outside the declared type, or a rewritten file)")
    return None
