"""Numeric Arrow columns as NumPy arrays without importing pandas.

pyarrow's own conversions (``to_numpy``, ``np.asarray``, ``fill_null``) import pandas when it
is installed (about 0.4 s, more than the start-up budget of ``orl fit`` and ``orl eval``); a
primitive column's values and validity bitmap are read from its buffers instead.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

_DTYPES = {pa.int64(): np.int64, pa.float64(): np.float64}


def column_to_numpy(col: pa.ChunkedArray, type_: pa.DataType) -> tuple[np.ndarray, np.ndarray]:
    """(values, missing) of a column cast to ``type_`` (``pa.int64()`` or ``pa.float64()``);
    missing entries read as 0. The cast raises ``pa.ArrowInvalid`` where values do not fit."""
    dtype = _DTYPES[type_]
    values, missing = [np.zeros(0, dtype)], [np.zeros(0, bool)]
    for chunk in col.cast(type_).chunks:
        n, offset = len(chunk), chunk.offset
        validity, data = chunk.buffers()[:2]
        if data is None or chunk.null_count == n:
            v = np.zeros(n, dtype)
        else:
            v = np.frombuffer(data, dtype, count=offset + n)[offset:]
        if validity is None or chunk.null_count == 0:
            m = np.zeros(n, bool)
        else:
            bits = np.frombuffer(validity, np.uint8)
            m = np.unpackbits(bits, count=offset + n, bitorder="little")[offset:] == 0
        values.append(np.where(m, 0, v) if m.any() else v)
        missing.append(m)
    return np.concatenate(values), np.concatenate(missing)


def column_as_float(col: pa.ChunkedArray) -> np.ndarray:
    """A numeric (integer or floating) column as float64, missing entries NaN; integers go
    through int64 as NumPy's ``astype(float)`` converts them."""
    if pa.types.is_unsigned_integer(col.type) and col.type.bit_width == 64:
        # beyond int64 (2**63 and up): straight to the nearest float, as NumPy converts
        values, missing = column_to_numpy(col.cast(pa.float64(), safe=False), pa.float64())
    elif pa.types.is_integer(col.type):
        values, missing = column_to_numpy(col, pa.int64())
        values = values.astype(float)
    else:
        values, missing = column_to_numpy(col, pa.float64())
    values[missing] = np.nan
    return values
