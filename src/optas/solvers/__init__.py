"""Solver backends, one module each; the public classes are re-exported by :mod:`optas.solver`."""
