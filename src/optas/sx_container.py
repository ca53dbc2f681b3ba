"""An ordered mapping from labels to symbolic CasADi arrays."""

from __future__ import annotations

from collections import OrderedDict
from typing import Dict, Iterable, List, Optional

import casadi as cs
import numpy as np


class SXContainer(OrderedDict):
    """Ordered ``label → SX`` mapping, stacked column-major in insertion order.

    Discreteness (integer variables) is recorded per container and per label;
    two containers never share it.
    """

    def __init__(self, *args, **kwargs):
        self._discrete: Dict[str, bool] = {}
        super().__init__(*args, **kwargs)

    def __setitem__(self, label: str, value) -> None:
        if label in self:
            raise KeyError(f"label {label!r} is already in use; labels must be unique")
        super().__setitem__(label, cs.SX(value) if not isinstance(value, cs.SX) else value)
        self._discrete.setdefault(label, False)

    def __add__(self, other: "SXContainer") -> "SXContainer":
        """Union of two containers (labels must not overlap)."""
        out = SXContainer()
        for source in (self, other):
            for label, value in source.items():
                out[label] = value
                if isinstance(source, SXContainer) and source.variable_is_discrete(label):
                    out._discrete[label] = True
        return out

    def __copy__(self) -> "SXContainer":
        out = SXContainer()
        out += self
        return out

    def __iadd__(self, other: "SXContainer") -> "SXContainer":
        for label, value in other.items():
            self[label] = value
            if isinstance(other, SXContainer) and other.variable_is_discrete(label):
                self._discrete[label] = True
        return self

    def __reduce__(self):
        return (_rebuild, (list(self.items()), dict(self._discrete)))

    def add(self, label: str, value, is_discrete: bool = False) -> None:
        """Add ``value`` under ``label``; ``is_discrete`` marks its entries integer."""
        self[label] = value
        self._discrete[label] = bool(is_discrete)

    def variable_is_discrete(self, label: str) -> bool:
        """True when the entries under ``label`` are integer."""
        return self._discrete.get(label, False)

    def has_discrete_variables(self) -> bool:
        """True when any label holds integer entries."""
        return any(self._discrete.get(label, False) for label in self)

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

    def zero(self) -> cs.DM:
        """A zero column of length :meth:`numel`."""
        return cs.DM.zeros(self.numel())

    def vec2dict(self, vec) -> Dict[str, cs.DM]:
        """Split a stacked vector back into ``label → DM`` (each reshaped to its m×n)."""
        v = cs.DM(vec) if not isinstance(vec, (cs.DM, cs.SX, cs.MX)) else vec
        if v.numel() != self.numel():
            raise ValueError(f"vec2dict expects {self.numel()} elements, got {v.numel()}")
        out: Dict[str, cs.DM] = {}
        i = 0
        for label, value in self.items():
            n = value.numel()
            out[label] = cs.reshape(v[i : i + n], value.shape[0], value.shape[1])
            i += n
        return out

    def dict2vec(self, d: Optional[dict]) -> cs.DM:
        """Stack a ``label → value`` dict into one column.

        Missing labels become zeros; keys this container does not hold are
        passed over (the solvers' ``reset_*`` methods report unknown keys).
        """
        d = d or {}
        parts = []
        for label, value in self.items():
            if label in d and d[label] is not None:
                parts.append(cs.vec(cs.DM(np.asarray(d[label], dtype=float)) if not isinstance(d[label], cs.DM) else d[label]))
            else:
                parts.append(cs.DM.zeros(value.numel()))
        if not parts:
            return cs.DM(0, 1)
        return cs.vertcat(*parts)

    def labels(self) -> Iterable[str]:
        """Labels in insertion order."""
        return list(self.keys())


def _rebuild(items, discrete):
    out = SXContainer()
    for label, value in items:
        out[label] = value
    out._discrete.update(discrete)
    return out
