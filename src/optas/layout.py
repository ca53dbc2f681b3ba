"""Where every labelled array of a built problem sits in its stacked vectors.

A :class:`Layout` is made once, with the problem, from its decision
variables, parameters and models; solvers read it and never look at the
models. It holds:

* a :class:`Slot` per decision-variable label (in ``x``) and per parameter
  label (in ``p``), column-major within each label, labels in insertion order;
* aliases: a model state name (``"kuka/q"``) stands for its ``/x`` label,
  with every ``ndof`` row accepted when the robot has parameter joints (the
  slot then knows which rows are optimised); ``"kuka/P"`` (older releases of
  the published package) stands for ``"kuka/q/p"``;
* the result plan: for each entry of ``solve()``'s dict, the indexes of its
  values in ``concat(x, p)``, so full model states with their parameter joints
  are one gather.

It holds only NumPy arrays and strings, so it pickles as it is.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from .sx_container import SXContainer

_Array = np.ndarray  # Layout's field ``np`` hides the module inside its class body


@dataclass(frozen=True)
class Slot:
    """Where one labelled ``m×n`` array sits in a stacked vector.

    Attributes:
        start: index of its first entry.
        shape: ``(m, n)``.
        rows: for a robot state name with parameter joints: the optimised rows of a full ``ndof``
            array (``None`` otherwise).
        full_rows: ``ndof`` when ``rows`` is set.
    """

    start: int
    shape: Tuple[int, int]
    rows: Optional[np.ndarray] = None
    full_rows: int = 0

    @property
    def size(self) -> int:
        """Number of entries, ``m·n``."""
        return self.shape[0] * self.shape[1]

    def indexes(self) -> np.ndarray:
        """Indexes of the entries in the stacked vector, as an ``m×n`` array (column-major stacking)."""
        return self.start + np.arange(self.size).reshape(self.shape, order="F")


def slots_of(container: SXContainer) -> Dict[str, Slot]:
    """A :class:`Slot` per label of ``container``, in the order of ``container.vec()``."""
    out, i = {}, 0
    for label, value in container.items():
        out[label] = Slot(i, tuple(value.shape))
        i += value.numel()
    return out


@dataclass
class Layout:
    """Labels, slots, aliases and the result plan of a built problem (see the module docstring).

    Attributes:
        nx, np: sizes of the stacked decision variables and parameters.
        x: decision-variable slots by label.
        p: parameter slots by label.
        x_aliases: model state name → slot (``"kuka/q"``).
        p_aliases: alias → parameter label (``"kuka/P"`` → ``"kuka/q/p"``).
        outputs: ``(label, index array into concat(x, p))`` for every entry of the result dict.
    """

    nx: int
    np: int
    x: Dict[str, Slot]
    p: Dict[str, Slot]
    x_aliases: Dict[str, Slot] = field(default_factory=dict)
    p_aliases: Dict[str, str] = field(default_factory=dict)
    outputs: List[Tuple[str, _Array]] = field(default_factory=list)

    @classmethod
    def of(cls, decision_variables: SXContainer, parameters: SXContainer, models: Sequence) -> "Layout":
        """The layout of a problem with these containers and models (robots and task models)."""
        x, p = slots_of(decision_variables), slots_of(parameters)
        nx = sum(s.size for s in x.values())
        layout = cls(nx, sum(s.size for s in p.values()), x, p)
        layout.outputs = [(label, slot.indexes()) for label, slot in x.items()]
        for model in models:
            param_rows = _parameter_joint_rows(model)
            for d in model.time_derivs:
                slot = x.get(model.state_optimized_name(d))
                if slot is None:
                    continue
                X = slot.indexes()
                if param_rows is None:  # a task model: its state is its variable
                    layout.x_aliases[model.state_name(d)] = slot
                    layout.outputs.append((model.state_name(d), X))
                    continue
                opt_rows, par_rows = param_rows
                if len(par_rows):
                    layout.x_aliases[model.state_name(d)] = Slot(slot.start, slot.shape, np.asarray(opt_rows),
                                                                 model.ndof)
                else:
                    layout.x_aliases[model.state_name(d)] = slot
                full = np.zeros((model.ndof, slot.shape[1]), dtype=int)
                full[opt_rows, :] = X
                if len(par_rows):
                    full[par_rows, :] = nx + p[model.state_parameter_name(d)].indexes()
                layout.outputs.append((model.state_name(d), full))
            if param_rows is not None and 0 in model.time_derivs and model.state_parameter_name(0) in p:
                # Label used by older releases of the published package.
                layout.p_aliases[f"{model.get_name()}/P"] = model.state_parameter_name(0)
        return layout

    def x_slot(self, key: str) -> Optional[Slot]:
        """The slot of decision-variable label or model state name ``key`` (``None`` when neither)."""
        return self.x.get(key) or self.x_aliases.get(key)

    def p_slot(self, key: str) -> Optional[Slot]:
        """The slot of parameter label or alias ``key`` (``None`` when neither)."""
        return self.p.get(self.p_aliases.get(key, key))


def _parameter_joint_rows(model: Any) -> Optional[Tuple[List[int], List[int]]]:
    """``(optimised rows, parameter rows)`` of a robot's joint vector; ``None`` for a task model."""
    if not hasattr(model, "optimized_joint_indexes"):
        return None
    return list(model.optimized_joint_indexes), list(model.parameter_joint_indexes)
