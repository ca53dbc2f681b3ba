"""The buffered evaluation of CasADi Functions the backends use (:mod:`optas.buffered_function`)."""

from ..buffered_function import BufferedFunction, SparsityPattern

__all__ = ["BufferedFunction", "SparsityPattern"]
