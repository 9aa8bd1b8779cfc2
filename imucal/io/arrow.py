"""pyarrow arrays as numpy arrays, read from their buffers (no pandas, no float64 detour).

pyarrow's own ``to_numpy`` and its compute functions with Python scalars import pandas
(about a second), which the log readers avoid; these helpers read the buffers directly.
:func:`decimal_ticks_to_ns` converts decimal time text (``1403636579.758555392`` s) to
int64 ns digit by digit, exactly.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from imucal.io.logs import IntArray

__all__ = ["arrow_to_numpy", "decimal_ticks_to_ns"]

_POW10 = 10 ** np.arange(19, dtype=np.int64)


def arrow_to_numpy(array: Any, dtype: Any) -> npt.NDArray[Any]:
    """A pyarrow (chunked) array of fixed-width numbers as a numpy array, without nulls.

    Reads the data buffers directly: pyarrow's own ``to_numpy`` imports pandas (about a
    second), which the log readers avoid. Nulls must have been excluded beforehand.

    Parameters
    ----------
    array
        ``pyarrow.Array`` or ``pyarrow.ChunkedArray`` of an integer or floating type.
    dtype
        The numpy dtype of that type (e.g. ``np.int64`` for ``int64``).
    """
    chunks = array.chunks if hasattr(array, "chunks") else [array]
    parts = []
    for chunk in chunks:
        if chunk.null_count:
            raise ValueError("array holds nulls")
        width = np.dtype(dtype).itemsize
        buffer = chunk.buffers()[1]
        parts.append(
            np.frombuffer(buffer, dtype=dtype, count=len(chunk), offset=chunk.offset * width)
            if len(chunk)
            else np.empty(0, dtype=dtype)
        )
    if len(parts) == 1:
        return parts[0]
    return np.concatenate(parts) if parts else np.empty(0, dtype=dtype)


def decimal_ticks_to_ns(column: Any, tick: int) -> IntArray | None:
    """Exact int64 ns from decimal text in ticks of ``tick`` ns; ``None`` when some cell
    needs the exact slow path (exponent, blanks, more digits than ns resolve, overflow,
    junk).

    Works on the string array's buffers with numpy (digit by digit, never through
    float64): pyarrow's compute functions with Python scalars would import pandas.

    Parameters
    ----------
    column
        ``pyarrow.StringArray`` or ``ChunkedArray`` of it: one time cell per row.
    tick
        Nanoseconds per unit of the text (1e9 for seconds).

    Returns
    -------
    numpy.ndarray or None
        Shape (n,), int64 ns.
    """
    chunks = column.chunks if hasattr(column, "chunks") else [column]
    parts: list[IntArray] = []
    for chunk in chunks:
        part = _decimal_chunk(chunk, tick)
        if part is None:
            return None
        parts.append(part)
    if not parts:
        return np.empty(0, dtype=np.int64)
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


def _decimal_chunk(chunk: Any, tick: int) -> IntArray | None:
    """:func:`decimal_ticks_to_ns` of one ``pyarrow.StringArray``."""
    n = len(chunk)
    if n == 0:
        return np.empty(0, dtype=np.int64)
    if chunk.null_count:
        return None
    cells = _character_matrix(chunk)
    if cells is None:
        return None
    chars, inside, lengths = cells
    position = np.arange(chars.shape[1])
    negative = chars[:, 0] == ord("-")
    body = inside.copy()
    body[:, 0] &= ~(negative | (chars[:, 0] == ord("+")))
    is_dot = body & (chars == ord("."))
    is_digit = body & (chars >= ord("0")) & (chars <= ord("9"))
    dots = is_dot.sum(axis=1)
    if np.any(dots > 1) or np.any(body & ~is_digit & ~is_dot):
        return None  # junk, blanks, an exponent: the exact path decides
    dot_at = np.where(dots == 1, np.argmax(is_dot, axis=1), lengths)[:, None]
    int_digits = is_digit & (position < dot_at)
    frac_digits = is_digit & (position > dot_at)
    n_int = int_digits.sum(axis=1)
    if np.any(n_int + frac_digits.sum(axis=1) == 0) or np.any(n_int > 18):
        return None
    digit = chars - ord("0")
    # integer part: the k-th digit from the dot weighs 10**k
    weight = np.clip(dot_at - 1 - position, 0, 18)
    int_value = np.where(int_digits, digit * _POW10[weight], 0).sum(axis=1)
    frac_value = np.zeros(n, dtype=np.int64)
    if frac_digits.any():
        fraction = _fraction_ns(digit, frac_digits, position - dot_at - 1, tick)
        if fraction is None:
            return None
        frac_value = fraction
    if np.any(int_value > (np.iinfo(np.int64).max - frac_value) // tick):
        return None
    total: IntArray = int_value * tick + frac_value
    total[negative] = -total[negative]
    return total


def _character_matrix(chunk: Any) -> tuple[IntArray, npt.NDArray[np.bool_], IntArray] | None:
    """The cells of a string array as a (n, width) matrix of byte codes (0 past a cell's
    end), which entries are inside a cell, and each cell's length; ``None`` when a cell
    is empty or longer than 40 characters (not a plain decimal)."""
    n = len(chunk)
    _, offset_buffer, data_buffer = chunk.buffers()
    offsets = np.frombuffer(offset_buffer, dtype=np.int32, count=n + 1, offset=chunk.offset * 4)
    lengths = (offsets[1:] - offsets[:-1]).astype(np.int64)
    width = int(lengths.max())
    if width == 0 or width > 40 or data_buffer is None:
        return None
    data = np.frombuffer(data_buffer, dtype=np.uint8)
    position = np.arange(width)
    inside = position < lengths[:, None]
    index = np.minimum(offsets[:-1, None].astype(np.int64) + position, data.size - 1)
    chars = np.where(inside, data[index], 0).astype(np.int64)
    return chars, inside, lengths


def _fraction_ns(
    digit: IntArray, frac_digits: npt.NDArray[np.bool_], frac_place: IntArray, tick: int
) -> IntArray | None:
    """The fraction digits' value in ns (``frac_place`` 0 for the first digit after the
    dot); ``None`` when ``tick`` is not a power of ten or a digit is finer than 1 ns."""
    resolution = len(str(tick)) - 1  # fraction digits one tick resolves
    if tick != 10**resolution:
        return None
    if np.any(frac_digits & (frac_place >= resolution) & (digit != 0)):
        return None  # finer than 1 ns: rounding is the exact path's job
    kept = frac_digits & (frac_place < resolution)
    exponent = np.clip(resolution - 1 - frac_place, 0, 18)
    value: IntArray = np.where(kept, digit * _POW10[exponent], 0).sum(axis=1)
    return value
