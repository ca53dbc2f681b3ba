"""An ordered mapping from labels to symbolic CasADi arrays."""

from __future__ import annotations

from collections import OrderedDict
from typing import Dict, Iterable, List, Optional

import casadi as cs
import numpy as np

from .exceptions import InputTypeError


class SXContainer(OrderedDict):
    """Ordered ``label → SX`` mapping, stacked column-major in insertion order.

    Discreteness (integer variables) is recorded per container and per label;
    two containers never share it. Copies (``copy()``, ``copy.copy``,
    ``copy.deepcopy``, ``SXContainer(other)``, pickling) carry it along.
    """

    def __init__(self, *args, **kwargs):
        self._discrete: Dict[str, bool] = {}
        super().__init__()
        self.update(*args, **kwargs)

    def __setitem__(self, label: str, value) -> None:
        """Add ``value`` (an ``SX``, or a Python/NumPy float) under a new ``label``.

        Raises:
            InputTypeError: ``value`` is of another type (also an ``AssertionError``, as published);
                checked before the label.
            KeyError: ``label`` is already held.
        """
        if not isinstance(value, (cs.SX, float)):
            raise InputTypeError(f"value for {label!r} must be a casadi.SX or a float, not {type(value).__name__}"
                                 + (" (convert it with casadi.SX(...))" if isinstance(value, (cs.DM, int, list, tuple,
                                                                                             np.ndarray)) else ""))
        if label in self:
            raise KeyError(f"label {label!r} is already in use; labels must be unique")
        super().__setitem__(label, cs.SX(value) if not isinstance(value, cs.SX) else value)
        # A fresh label: never inherit the flag of a label deleted earlier.
        self._discrete[label] = False

    def __delitem__(self, label: str) -> None:
        super().__delitem__(label)
        self._discrete.pop(label, None)

    def update(self, *args, **kwargs) -> None:
        """Add every entry of a mapping / iterable of pairs (and keywords), carrying discreteness."""
        if len(args) > 1:
            raise TypeError(f"update expected at most 1 positional argument, got {len(args)}")
        sources = list(args) + ([kwargs] if kwargs else [])
        for source in sources:
            if isinstance(source, SXContainer):
                self.__iadd__(source)
                continue
            items = source.items() if hasattr(source, "items") else source
            for label, value in items:
                self[label] = value

    def __add__(self, other: "SXContainer") -> "SXContainer":
        """Union of two containers (labels must not overlap, else ``KeyError``; ``InputTypeError`` for a
        non-container)."""
        if not isinstance(other, SXContainer):
            raise InputTypeError(f"an SXContainer adds only another SXContainer, not {type(other).__name__}")
        out = SXContainer()
        out += self
        out += other
        return out

    def __iadd__(self, other: "SXContainer") -> "SXContainer":
        items = other.items() if hasattr(other, "items") else other
        for label, value in items:
            self[label] = value
            if isinstance(other, SXContainer) and other.variable_is_discrete(label):
                self._discrete[label] = True
        return self

    def copy(self) -> "SXContainer":
        """Shallow copy (same SX objects, same discreteness)."""
        out = SXContainer()
        out += self
        return out

    __copy__ = copy

    def __deepcopy__(self, memo) -> "SXContainer":
        import copy as _copy

        out = SXContainer()
        memo[id(self)] = out
        for label, value in self.items():
            out[label] = _copy.deepcopy(value, memo)
        out._discrete.update({k: v for k, v in self._discrete.items() if k in out})
        return out

    def __reduce__(self):
        discrete = {k: v for k, v in self._discrete.items() if k in self}
        if _casadi_pickle_context() is not None:
            # Inside ``casadi.global_pickle_context()``: let CasADi pickle the
            # SX objects, so that symbols shared with other pickled objects stay shared.
            return (_rebuild, (list(self.items()), discrete))
        # Otherwise serialise all entries together (symbols shared between
        # entries stay shared); no CasADi pickle context is needed.
        serializer = cs.StringSerializer()
        serializer.pack(list(self.values()))
        return (_rebuild_serialized, (list(self.keys()), serializer.encode(), discrete))

    def add(self, label: str, value, is_discrete: bool = False) -> None:
        """Add ``value`` under ``label``; ``is_discrete`` marks its entries integer."""
        self[label] = value
        self._discrete[label] = bool(is_discrete)

    def variable_is_discrete(self, label: str) -> bool:
        """True when the entries under ``label`` are integer (False for a label not held)."""
        return label in self and self._discrete.get(label, False)

    def has_discrete_variables(self) -> bool:
        """True when any label holds integer entries."""
        return any(self.variable_is_discrete(label) for label in self)

    def discrete(self) -> List[bool]:
        """One bool per scalar of :meth:`vec`, True where the entry is integer."""
        out: List[bool] = []
        for label, value in self.items():
            out += [self.variable_is_discrete(label)] * value.numel()
        return out

    def vec(self) -> cs.SX:
        """All entries stacked into one column, each vectorised column-major."""
        if not self:
            return cs.SX(0, 1)
        return cs.vertcat(*(cs.vec(v) for v in self.values()))

    def numel(self) -> int:
        """Number of scalars held."""
        return sum(v.numel() for v in self.values())

    def zero(self) -> Dict[str, cs.DM]:
        """``label → zero DM`` of that label's m×n shape, in insertion order (as published)."""
        return {label: cs.DM.zeros(*value.shape) for label, value in self.items()}

    def vec2dict(self, vec) -> Dict[str, cs.DM]:
        """Split a stacked vector back into ``label → DM`` (each reshaped to its m×n, column-major).

        ``SX``/``MX`` input gives entries of that type.
        """
        v = cs.DM(vec) if not isinstance(vec, (cs.DM, cs.SX, cs.MX)) else vec
        if v.numel() != self.numel():
            raise ValueError(f"vec2dict expects {self.numel()} elements, got {v.numel()}")
        v = cs.vec(v)
        out: Dict[str, cs.DM] = {}
        i = 0
        for label, value in self.items():
            n = value.numel()
            out[label] = cs.reshape(v[i : i + n], value.shape[0], value.shape[1])
            i += n
        return out

    def dict2vec(self, d: Optional[dict]) -> cs.DM:
        """Stack a ``label → value`` dict into one column (column-major per entry).

        Missing labels (or ``None`` values) become zeros; keys this container
        does not hold are passed over (the solvers' ``reset_*`` methods report
        unknown keys). A value must have the label's m×n shape, or be a vector
        with m·n elements; otherwise ``ValueError`` names the label.
        """
        d = d or {}
        parts = []
        for label, value in self.items():
            if label in d and d[label] is not None:
                given = d[label]
                dm = given if isinstance(given, cs.DM) else cs.DM(np.asarray(given, dtype=float))
                shape_ok = dm.shape == value.shape or (
                    dm.numel() == value.numel() and (dm.is_vector() or dm.numel() == 0)
                )
                if not shape_ok:
                    raise ValueError(
                        f"value for {label!r} has shape {dm.shape}, expected {value.shape}"
                    )
                parts.append(cs.vec(dm))
            else:
                parts.append(cs.DM.zeros(value.numel()))
        if not parts:
            return cs.DM(0, 1)
        return cs.vertcat(*parts)

    def labels(self) -> Iterable[str]:
        """Labels in insertion order."""
        return list(self.keys())


def _casadi_pickle_context():
    getter = getattr(getattr(cs, "casadi", None), "_current_pickle_context", None)
    return getter() if getter is not None else None


def _rebuild(items, discrete):
    out = SXContainer()
    for label, value in items:
        out[label] = value
    out._discrete.update(discrete)
    return out


def _rebuild_serialized(labels, data, discrete):
    values = cs.StringDeserializer(data).unpack() if labels else []
    out = SXContainer()
    for label, value in zip(labels, values):
        out[label] = value
    out._discrete.update(discrete)
    return out
