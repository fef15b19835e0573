"""How the checkers compare an answer with the expected value, and tell whether inputs were changed.

:func:`allclose` is the default comparison of :class:`gspfk.course.checking.Exercise`; the other
helpers let the checker say *how* an answer is wrong in one line: a precision failure (a tiny
relative gap, :func:`relative_gap`), NaN where numbers were expected (:func:`has_nonfinite`), or an
answer that wrote into its inputs (:func:`same_value`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

__all__ = ["allclose", "has_nonfinite", "relative_gap", "same_value", "to_numpy"]


def to_numpy(x) -> np.ndarray:
    """``x`` as a NumPy array (float64 for floating tensors); raises for what is not array-like."""
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().to(torch.float64).numpy() if x.is_floating_point() else x.cpu().numpy()
    if callable(x) or isinstance(x, (set, frozenset, dict, str)):
        raise TypeError(f"a {type(x).__name__} is not an array")
    return np.asarray(x)


def _numeric(x) -> np.ndarray | None:
    """``x`` as a float64 array where it is a tensor, array or real number (or a flat tuple of them)."""
    try:
        a = to_numpy(x)
    except Exception:  # noqa: BLE001 - not numeric: the caller simply skips its numeric diagnosis
        return None
    if a.dtype == object or not (np.issubdtype(a.dtype, np.number) or a.dtype == bool):
        return None
    return a.astype(np.float64)


def has_nonfinite(got, want) -> bool:
    """True where ``got`` holds NaN or infinity and ``want`` (of the same shape) does not."""
    g, w = _numeric(got), _numeric(want)
    if g is None or w is None or g.shape != w.shape:
        return False
    return bool(not np.all(np.isfinite(g)) and np.all(np.isfinite(w)))


def relative_gap(got, want) -> float | None:
    """``max |got - want| / max |want|`` for numeric values of one shape (tuples item by item, the
    largest gap), else ``None``: the size of a miss, to tell a precision failure from a wrong idea."""
    if isinstance(want, (tuple, list)) and isinstance(got, (tuple, list)) and len(got) == len(want):
        gaps = [relative_gap(g, w) for g, w in zip(got, want, strict=True)]
        return None if any(x is None for x in gaps) else max(gaps, default=0.0)
    g, w = _numeric(got), _numeric(want)
    if g is None or w is None or g.shape != w.shape or not np.all(np.isfinite(g)):
        return None
    if g.size == 0:
        return 0.0
    return float(np.max(np.abs(g - w)) / max(float(np.max(np.abs(w))), 1e-300))


def same_value(a, b) -> bool:
    """True where ``a`` and ``b`` hold the same data (tensors bit for bit, NaN equal to NaN):
    whether an answer left the copy of its inputs as it found them."""
    if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
        if not (isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor)):
            return False
        return a.shape == b.shape and a.dtype == b.dtype and bool(torch.equal(a.nan_to_num(0.5), b.nan_to_num(0.5)))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=np.asarray(a).dtype.kind == "f")
    if isinstance(a, (tuple, list)) and isinstance(b, (tuple, list)):
        return len(a) == len(b) and all(same_value(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same_value(a[k], b[k]) for k in a)
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        fields = [f.name for f in dataclasses.fields(a)]
        return all(same_value(getattr(a, f), getattr(b, f, None)) for f in fields)
    if isinstance(a, torch.nn.Module) and isinstance(b, torch.nn.Module):
        return same_value(a.state_dict(), b.state_dict())
    try:
        return bool(a == b)
    except Exception:  # noqa: BLE001 - values we cannot compare are taken as unchanged
        return True


def _compare_sets(got, want) -> str | None:
    if not isinstance(got, (set, frozenset, list, tuple)):
        return f"expected a set of {len(want)} items, got {type(got).__name__}"
    try:
        got_set = set(got)
    except TypeError as e:
        return f"could not read the answer as a set ({e})"
    if got_set == want:
        return None
    missing, extra = want - got_set, got_set - want
    return f"{len(missing)} expected items missing, {len(extra)} unexpected items"


def allclose(atol: float = 1e-8, rtol: float = 1e-6) -> Callable[[Any, Any], str | None]:
    """A comparison for tensors, arrays, numbers, sets and (nested) tuples or lists of them: ``None``
    when ``got`` equals ``want`` to the tolerances, else a sentence saying how it differs."""

    def compare(got, want) -> str | None:
        if isinstance(want, (tuple, list)):
            if not isinstance(got, (tuple, list)) or len(got) != len(want):
                return f"expected a tuple of {len(want)} values, got {type(got).__name__}"
            for i, (g, w) in enumerate(zip(got, want, strict=True)):
                why = compare(g, w)
                if why:
                    return f"item {i}: {why}"
            return None
        if isinstance(want, (set, frozenset)):
            return _compare_sets(got, want)
        try:
            g, w = to_numpy(got), to_numpy(want)
        except Exception:  # noqa: BLE001 - anything not array-like is simply wrong here
            return f"expected an array or tensor, got {type(got).__name__}"
        if g.shape != w.shape:
            return f"shape {tuple(g.shape)} where {tuple(w.shape)} was expected"
        if g.dtype == object or not (np.issubdtype(g.dtype, np.number) or g.dtype == bool):
            return f"expected numbers, got an array of {g.dtype}"
        if not np.all(np.isfinite(g)):
            return "the answer holds NaN or infinite values"
        if not np.allclose(g, w, atol=atol, rtol=rtol):
            err = float(np.max(np.abs(g - w)))
            return f"largest difference {err:.3g} (tolerance {atol:g} + {rtol:g} x |expected|)"
        return None

    return compare
