"""Conversions of Python and numpy inputs for the native module, with clear errors."""

from __future__ import annotations

import numbers
from collections.abc import Mapping
from typing import Any

import numpy as np

from ._ephe import EpheError

_FLOAT64 = np.dtype(np.float64)


def _first_non_number(values: np.ndarray) -> tuple[int, object] | None:
    """The index and value of the first entry of an object array that is not a real number."""
    for i, v in enumerate(values.ravel()):
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real):
            return i, v
    return None


def float_vector(value: Any, what: str) -> np.ndarray:
    """``value`` as a contiguous 1-D float64 array, or :class:`EpheError`.

    ``value`` is any 1-D array-like of real numbers (lists, tuples, numpy arrays of any real
    dtype, non-contiguous views); ``what`` names it in the error messages. NaN and infinity
    pass (the Rust side rejects them with its own message).
    """
    # The common case (a float64 vector from numpy), before the checks below.
    if type(value) is np.ndarray and value.dtype is _FLOAT64 and value.ndim == 1:
        return np.ascontiguousarray(value)
    if isinstance(value, (str, bytes)):
        raise EpheError(f"{what} must be numbers, got the string {value!r}")
    try:
        a = np.asarray(value)
    except (TypeError, ValueError) as e:
        raise EpheError(f"{what} must be a 1-D array of numbers: {e}") from None
    kind = a.dtype.kind
    if kind in "USa":
        raise EpheError(f"{what} must be numbers, got strings (dtype {a.dtype})")
    if kind == "b":
        raise EpheError(f"{what} must be numbers, got booleans")
    if kind == "O":
        bad = _first_non_number(a)
        if bad is not None:
            raise EpheError(f"{what}[{bad[0]}] is {bad[1]!r}, not a number")
        a = a.astype(np.float64)
    elif kind not in "iuf":
        raise EpheError(f"{what} must be real numbers, got dtype {a.dtype}")
    if a.ndim != 1:
        raise EpheError(
            f"{what} must be a 1-D array, got shape {a.shape}; pass one value per entry"
        )
    return np.ascontiguousarray(a, dtype=np.float64)


def float_matrix(value: Any, what: str) -> np.ndarray:
    """``value`` as a contiguous 2-D float64 array (rows are parameter vectors)."""
    if isinstance(value, (str, bytes)):
        raise EpheError(f"{what} must be numbers, got the string {value!r}")
    try:
        a = np.asarray(value)
    except (TypeError, ValueError) as e:
        raise EpheError(f"{what} must be a 2-D array of numbers: {e}") from None
    if a.dtype.kind not in "iuf":
        raise EpheError(f"{what} must be real numbers, got dtype {a.dtype}")
    if a.ndim != 2:
        raise EpheError(
            f"{what} must be a 2-D array of shape (episodes, parameters), got shape {a.shape}"
        )
    return np.ascontiguousarray(a, dtype=np.float64)


def seed_vector(value: Any, what: str = "seeds") -> np.ndarray:
    """``value`` as a contiguous 1-D uint64 array of seeds (integers in 0..2**64)."""
    if isinstance(value, (str, bytes)):
        raise EpheError(f"{what} must be integers, got the string {value!r}")
    try:
        # Python ints are read one by one: numpy would turn a list holding ints above 2**63
        # into float64, losing the seeds' low bits.
        a = value if isinstance(value, np.ndarray) else np.asarray(value, dtype=object)
    except (TypeError, ValueError) as e:
        raise EpheError(f"{what} must be a 1-D array of integers: {e}") from None
    if a.ndim != 1:
        raise EpheError(f"{what} must be a 1-D array, got shape {a.shape}")
    if a.dtype.kind == "O":
        if any(isinstance(v, bool) or not isinstance(v, numbers.Integral) for v in a):
            raise EpheError(f"{what} must be integers in 0..2**64")
        if any(not 0 <= int(v) < 2**64 for v in a):
            raise EpheError(f"{what} must lie in 0..2**64")
        return np.array([int(v) for v in a], dtype=np.uint64)
    if a.dtype.kind == "i":
        if a.size and a.min() < 0:
            raise EpheError(f"{what} must be >= 0, got {a.min()}")
    elif a.dtype.kind != "u" and a.size:
        raise EpheError(f"{what} must be integers, got dtype {a.dtype}")
    return np.ascontiguousarray(a, dtype=np.uint64)


def setting(name: str, value: Any) -> Any:
    """A config setting as the Rust config reads it: bool, int, float, str, list of floats,
    or a table of those (``baseline={...}``, a restarted method's ``base``; None values
    are left out)."""
    if isinstance(value, Mapping):
        return {str(k): setting(f"{name}.{k}", v) for k, v in value.items() if v is not None}
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    if isinstance(value, str):
        return value
    a = np.asarray(value)
    if a.ndim == 0:
        return setting(name, a.item())
    return float_vector(a, name).tolist()
