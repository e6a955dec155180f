"""orl_cli.utils.arrow: numeric Arrow columns read from their buffers, as pyarrow converts them."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest

from orl_cli.utils.arrow import column_as_float, column_to_numpy


def test_chunks_offsets_and_nulls_read_as_pyarrow_reads_them():
    a = pa.array([5, None, 7, 8, None, 10], pa.int32())
    col = pa.chunked_array([a.slice(1, 4), pa.array([1, 2], pa.int32()), a.slice(0, 0)])
    values, missing = column_to_numpy(col, pa.int64())
    np.testing.assert_array_equal(missing, [True, False, False, True, False, False])
    np.testing.assert_array_equal(values, [0, 7, 8, 0, 1, 2])
    expected = col.cast(pa.int64()).fill_null(0).to_numpy()
    np.testing.assert_array_equal(values, expected)
    assert values.dtype == np.int64 and values.flags.writeable


def test_floats_and_integers_as_float():
    col = pa.chunked_array([pa.array([0.5, None, np.nan]), pa.array([2.0])])
    np.testing.assert_array_equal(column_as_float(col), [0.5, np.nan, np.nan, 2.0])
    ints = pa.chunked_array([pa.array([3, None], pa.uint8())])
    np.testing.assert_array_equal(column_as_float(ints), [3.0, np.nan])


def test_all_null_and_empty_columns():
    values, missing = column_to_numpy(pa.chunked_array([pa.nulls(3)]), pa.int64())
    assert missing.all() and (values == 0).all()
    values, missing = column_to_numpy(pa.chunked_array([], pa.int64()), pa.int64())
    assert values.shape == missing.shape == (0,)


def test_values_beyond_int64_raise():
    with pytest.raises(pa.ArrowInvalid):
        column_to_numpy(pa.chunked_array([pa.array([2**63], pa.uint64())]), pa.int64())
