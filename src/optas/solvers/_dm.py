"""Fast ``casadi.DM`` construction from NumPy values, for the result dict of every solve.

Building a small ``DM`` from an array through CasADi's Python constructor
costs about 12 µs, most of it SWIG resolving the constructor's overloads; a
solve of a 7-DoF IK problem costs less than twice that. :class:`DMView`
creates the ``DM`` from its sparsity (no overload search) and copies the
values straight into its nonzeros.

That copy relies on where ``casadi::Matrix<double>`` keeps its nonzeros (a
``std::vector<double>`` at a fixed offset in the object). :func:`fast_path_works`
checks the layout once per process: it reads a ``DM`` built the normal way,
then writes into a fresh one only after finding its buffer where and as long
as expected. If anything differs (another CasADi or compiler), every ``DM`` is
built with the ordinary constructor instead. The values are the same either way.

The copies themselves are functions of a small CPython extension module
(:func:`native_extension`, compiled once and cached), where Python's headers
are installed: a ctypes call converts its arguments through libffi every time,
about 1 µs warm and several µs in a control loop whose other work leaves that
path cold. Without the headers or a compiler, ctypes does the same work.
"""

from __future__ import annotations

import ctypes
import functools
import sys
from types import ModuleType
from typing import Any, Callable, Dict, List, Optional, Tuple, cast

import casadi as cs
import numpy as np

_U64 = ctypes.c_uint64
_WORD = ctypes.sizeof(ctypes.c_void_p)
#: the nonzeros vector (begin, end pointers) sits after the vtable and the Sparsity handle
_BEGIN, _END = 2 * _WORD, 3 * _WORD


def _new_dm(sparsity: cs.Sparsity) -> cs.DM:
    dm = ResultDM.__new__(ResultDM)
    cs._casadi.DM_swiginit(dm, cs._casadi.new_DM(sparsity))
    return dm


class ResultDM(cs.DM):
    """The ``DM`` a solve returns: a ``casadi.DM`` in every respect, whose conversion to NumPy
    (``np.asarray(dm)``, ``dm.full()``) reads its own nonzeros directly (:func:`dense_values`), in
    about a third of the time of CasADi's own through SWIG. It reads the current values, so a DM
    changed in place converts as changed; arithmetic on it gives plain ``DM`` objects.
    """

    __slots__ = ()

    def __array__(self, dtype: Any = None, copy: Optional[bool] = None) -> np.ndarray:
        values = dense_values(self)
        if values is None:
            values = cs.DM.full(self)
        return values if dtype is None else values.astype(dtype, copy=False)

    def full(self) -> np.ndarray:
        """The values as a dense ``size1 × size2`` array (as ``casadi.DM.full``)."""
        values = dense_values(self)
        return cast(np.ndarray, cs.DM.full(self)) if values is None else values


def _nonzeros_address(dm: cs.DM) -> int:
    return _U64.from_address(int(dm.this) + _BEGIN).value


#: a ``DM``'s sparsity node sits in its second word, and the node's pattern vector
#: ``[nrow, ncol, colind…, row…]`` starts at the node's fourth word (checked by :func:`fast_path_works`)
_NODE, _PATTERN = _WORD, 3 * _WORD
_PAIR = ctypes.c_int64 * 2


def _shape(dm: cs.DM) -> Tuple[int, int]:
    """``dm.shape`` read from its sparsity's pattern (SWIG's ``shape`` costs about 8 µs, this 1 µs)."""
    node = _U64.from_address(int(dm.this) + _NODE).value
    m, n = _PAIR.from_address(_U64.from_address(node + _PATTERN).value)
    return m, n


@functools.cache
def fast_path_works() -> bool:
    """True when a ``DM``'s nonzeros are where :class:`DMView` writes them and its shape where
    :func:`_shape` reads it (checked once)."""
    if _WORD != 8 or not hasattr(cs._casadi, "DM_swiginit"):
        return False
    try:
        probe_values = [1.5, -2.25, 3.125]
        probe = cs.DM(probe_values)
        base = int(probe.this)
        begin = _U64.from_address(base + _BEGIN).value
        end = _U64.from_address(base + _END).value
        if begin == 0 or end - begin != 8 * len(probe_values):
            return False
        if list((ctypes.c_double * 3).from_address(begin)) != probe_values:
            return False
        sp = cs.Sparsity.dense(3, 1)
        fresh = _new_dm(sp)
        base = int(fresh.this)
        begin = _U64.from_address(base + _BEGIN).value
        if _U64.from_address(base + _END).value - begin != 24:
            return False
        source = np.array([4.0, 5.0, -6.0])
        ctypes.memmove(begin, source.ctypes.data, 24)
        if not (fresh.nonzeros() == [4.0, 5.0, -6.0] and fresh.sparsity() == sp):
            return False
        return all(_shape(cs.DM(np.ones(shape))) == shape for shape in ((3, 1), (2, 5), (1, 4), (6, 3)))
    except Exception:
        return False


class DMView:
    """Fresh ``DM`` objects of one sparsity from fixed entries of a NumPy buffer.

    Args:
        sparsity: the ``DM``'s sparsity; nonzeros in CasADi's (column-major) order.
        source: a contiguous float64 array that stays the same object (it is read by address).
        index: positions in ``source`` of the nonzeros, in that order.

    Each call returns a ``DM`` with the current values of ``source[index]`` that no one else holds:
    the one of the previous call when nothing but this view refers to it any more (a control loop
    that reads each result and drops it: making a ``DM`` through SWIG costs about 6 µs, writing its
    values 0.3 µs), else a new one. A result someone keeps, in a dict, a list or a name, is never
    written again.
    """

    def __init__(self, sparsity: cs.Sparsity, source: np.ndarray, index: np.ndarray):
        if source.dtype != np.float64 or not source.flags.c_contiguous:
            raise ValueError("DMView needs a contiguous float64 source buffer")
        self.sparsity = sparsity
        self._source = source
        self._index = np.asarray(index, dtype=np.intp).ravel()
        n = self._index.size
        if n != sparsity.nnz():
            raise ValueError(f"DMView: {n} indices for a sparsity with {sparsity.nnz()} nonzeros")
        self._nbytes = 8 * n
        start = int(self._index[0]) if n else 0
        self._contiguous = n == 0 or bool(np.array_equal(self._index, np.arange(start, start + n)))
        self._gathered = np.empty(n)
        if self._contiguous:
            self._address = source.ctypes.data + 8 * start
            self._values = source[start: start + n]  # a view: always the current values
        else:
            self._address = self._gathered.ctypes.data
            self._values = self._gathered
        self._fast = fast_path_works()
        extension = native_extension() if self._fast else None
        self._refresh = extension.refresh if extension is not None else None
        self._last: Optional[cs.DM] = None
        self._last_address = 0  # the C++ object of _last
        self._head: Any = None  # its sparsity node and the begin and end of its nonzeros, read in place
        self._last_head: List[int] = []  # ... as they were when it was made

    def __call__(self) -> cs.DM:
        if not self._contiguous:
            np.take(self._source, self._index, out=self._gathered)
        if not self._fast:
            return cs.DM(self.sparsity, self._values)
        dm = self._last
        # 3: this attribute, the name dm and getrefcount's own argument, so no one else can see the
        # values change; and the same pattern and buffer as made (whoever dropped it may have resized it)
        if dm is not None and sys.getrefcount(dm) <= 3:
            if self._refresh is not None:
                if not self._refresh(self._last_address, self._last_head[0], self._last_head[1], self._address,
                                     self._nbytes):
                    return dm
            elif self._head[:] == self._last_head:
                ctypes.memmove(self._last_head[1], self._address, self._nbytes)
                return dm
        dm = self._last = _new_dm(self.sparsity)
        self._last_address = int(dm.this)
        self._head = _HEAD.from_address(self._last_address + _NODE)  # valid while this view holds dm
        self._last_head = self._head[:]
        ctypes.memmove(self._last_head[1], self._address, self._nbytes)
        return dm


def dense_values(dm: cs.DM) -> Optional[np.ndarray]:
    """The values of a dense ``dm`` as a new ``size1 × size2`` array.

    ``None`` when that is not possible (a sparse ``DM``, or :func:`fast_path_works` found another
    layout); the caller then converts the ordinary way. Through SWIG, ``DM.full()`` and
    ``dm.shape`` each cost several µs (10 and 8 on a loaded 2-core machine), and ``dm.nonzeros()``
    builds a Python list; this reads the shape from the sparsity and copies the nonzeros straight
    from the ``DM``'s memory, which a control loop that passes DM seeds and parameters pays for
    every one.
    """
    extension = native_extension()
    if extension is not None and fast_path_works():
        read = extension.read_dense(int(dm.this))
        if read is None:
            return None
        m, n, values = read
        dense: np.ndarray = np.frombuffer(values).reshape((n, m)).T  # column-major; writable (a bytearray)
        return dense
    head = dense_head(dm)
    if head is None:
        return None
    m, n, begin = head
    if not m * n:
        return np.zeros((m, n))
    out: np.ndarray = np.array(_doubles(m * n).from_address(begin)).reshape((n, m)).T  # column-major
    return out


_HEAD = ctypes.c_uint64 * 3
#: shape of each sparsity node seen by :func:`dense_head`; the node is kept alive by the ``Sparsity``
#: beside it, so its address cannot be reused by another pattern while it is a key here
_SHAPES: Dict[int, Tuple[int, int]] = {}
_KEPT: List[cs.Sparsity] = []
_MAX_SHAPES = 256


def dense_head(dm: cs.DM) -> Optional[Tuple[int, int, int]]:
    """``(size1, size2, address of the nonzeros)`` of a dense ``dm``, for a caller that copies its
    values straight into a buffer of its own (``ctypes.memmove``, column-major); ``None`` for a
    sparse ``DM`` (its nonzeros are not every entry) or where :func:`fast_path_works` found another
    layout."""
    if not _SHAPES and not fast_path_works():  # a shape is remembered only once the layout checked out
        return None
    # one read of the node pointer and the nonzeros' begin and end (each ctypes read costs ~0.3 µs;
    # a slice unpacks faster than the array); CasADi shares one node among equal patterns, so the
    # shape is almost always a dictionary hit
    node, begin, end = _HEAD.from_address(int(dm.this) + _NODE)[:]
    shape = _SHAPES.get(node)
    if shape is None:
        m, n = _PAIR.from_address(_U64.from_address(node + _PATTERN).value)[:]
        if len(_SHAPES) < _MAX_SHAPES:
            _KEPT.append(dm.sparsity())
            _SHAPES[node] = (m, n)
    else:
        m, n = shape
    return (m, n, begin) if end - begin == 8 * m * n else None


#: copies a dense DM's nonzeros into a buffer in one call (``dm`` a ``casadi::Matrix<double>*``, its
#: layout as :func:`fast_path_works` checked it); 0 when the DM is dense of shape m × n, or a vector of
#: m·n entries for a vector slot
_COPY_BODY = """
static int optas_copy_dense_dm(const char* dm, double* destination, int64_t m, int64_t n) {
  const char* node = *(const char* const*) (dm + %(node)d);
  const double* begin = *(const double* const*) (dm + %(begin)d);
  const double* end = *(const double* const*) (dm + %(end)d);
  const int64_t* pattern = *(const int64_t* const*) (node + %(pattern)d);
  int64_t dm_m = pattern[0], dm_n = pattern[1];
  if (end - begin != dm_m * dm_n) return -1; /* sparse: its nonzeros are not every entry */
  if ((dm_m != m || dm_n != n)
      && !(dm_m * dm_n == m * n && (dm_m == 1 || dm_n == 1) && (m == 1 || n == 1))) return -2;
  memcpy(destination, begin, 8 * (size_t) (m * n));
  return 0;
}
"""

#: the copy as a plain C function, called through ctypes (about 1 µs a call)
_COPY_SOURCE = """
#include <stdint.h>
#include <string.h>
""" + _COPY_BODY + """
int optas_copy_dense_dm_c(const char* dm, double* destination, int64_t m, int64_t n) {
  return optas_copy_dense_dm(dm, destination, m, n);
}
"""

#: the copy as a CPython extension function ``copy(dm_address, destination_address, m, n)`` (about
#: 0.1 µs a call: ctypes converts its arguments through libffi on every call)
_EXTENSION_SOURCE = """
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>
""" + _COPY_BODY + """
static PyObject* copy(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
  if (nargs != 4) {
    PyErr_SetString(PyExc_TypeError, "copy(dm_address, destination_address, m, n)");
    return NULL;
  }
  const char* dm = (const char*) PyLong_AsVoidPtr(args[0]);
  double* destination = (double*) PyLong_AsVoidPtr(args[1]);
  long long m = PyLong_AsLongLong(args[2]), n = PyLong_AsLongLong(args[3]);
  if (PyErr_Occurred()) return NULL;
  return PyLong_FromLong(optas_copy_dense_dm(dm, destination, m, n));
}
static PyObject* refresh(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
  /* refresh(dm_address, node, begin, source_address, nbytes): the source's bytes into the DM's
     nonzeros when the DM still has that pattern node and that buffer (0), else nothing (1) */
  if (nargs != 5) {
    PyErr_SetString(PyExc_TypeError, "refresh(dm_address, node, begin, source_address, nbytes)");
    return NULL;
  }
  const char* dm = (const char*) PyLong_AsVoidPtr(args[0]);
  const char* node = (const char*) PyLong_AsVoidPtr(args[1]);
  char* begin = (char*) PyLong_AsVoidPtr(args[2]);
  const char* source = (const char*) PyLong_AsVoidPtr(args[3]);
  Py_ssize_t nbytes = PyLong_AsSsize_t(args[4]);
  if (PyErr_Occurred()) return NULL;
  const char* now_node = *(const char* const*) (dm + %(node)d);
  char* now_begin = *(char* const*) (dm + %(begin)d);
  const char* now_end = *(const char* const*) (dm + %(end)d);
  if (now_node != node || now_begin != begin || now_end - now_begin != nbytes) return PyLong_FromLong(1);
  if (nbytes) memcpy(begin, source, (size_t) nbytes);
  return PyLong_FromLong(0);
}
static PyObject* read_dense(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
  /* read_dense(dm_address) -> (m, n, bytearray of its m*n values, column-major), or None when the
     DM is sparse */
  if (nargs != 1) {
    PyErr_SetString(PyExc_TypeError, "read_dense(dm_address)");
    return NULL;
  }
  const char* dm = (const char*) PyLong_AsVoidPtr(args[0]);
  if (PyErr_Occurred()) return NULL;
  const char* node = *(const char* const*) (dm + %(node)d);
  const char* begin = *(const char* const*) (dm + %(begin)d);
  const char* end = *(const char* const*) (dm + %(end)d);
  const int64_t* pattern = *(const int64_t* const*) (node + %(pattern)d);
  int64_t m = pattern[0], n = pattern[1];
  if (end - begin != 8 * m * n) Py_RETURN_NONE;
  PyObject* values = PyByteArray_FromStringAndSize(begin, (Py_ssize_t) (end - begin));
  if (values == NULL) return NULL;
  return Py_BuildValue("(LLN)", (long long) m, (long long) n, values);
}
static PyMethodDef methods[] = {
  {"copy", (PyCFunction) (void (*)(void)) copy, METH_FASTCALL, "copy a dense DM's values"},
  {"refresh", (PyCFunction) (void (*)(void)) refresh, METH_FASTCALL, "write a DM's values again"},
  {"read_dense", (PyCFunction) (void (*)(void)) read_dense, METH_FASTCALL, "a dense DM's shape and values"},
  {NULL, NULL, 0, NULL},
};
static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "%(module)s", NULL, -1, methods};
PyMODINIT_FUNC PyInit_%(module)s(void) { return PyModule_Create(&module); }
"""
_EXTENSION = "optas_dm_copy_ext"
_OFFSETS = {"node": _NODE, "begin": _BEGIN, "end": _END, "pattern": _PATTERN}


@functools.cache
def native_dm_copy() -> Optional[Callable[[int, int, int, int], int]]:
    """``copy(dm_address, destination_address, m, n) → 0`` when it copied a dense ``DM``'s values into
    the destination (see :data:`_COPY_BODY`); ``None`` where the layout check failed or no C
    compiler is found (:func:`dense_head` and a memmove then do it). One native call instead of
    three ctypes reads and a memmove: on the fig-8 cycle with three DM inputs, 2 µs less per cycle.
    A CPython extension function where Python's headers are installed (:func:`native_extension`),
    else a ctypes call."""
    if _WORD != 8 or not fast_path_works():
        return None
    extension = native_extension()
    if extension is not None:
        copy: Callable[[int, int, int, int], int] = extension.copy
        return copy
    from ..codegen import compiled_c_source

    library = compiled_c_source("optas_dm_copy", _COPY_SOURCE % _OFFSETS)
    if library is None:
        return None
    function = ctypes.CDLL(str(library)).optas_copy_dense_dm_c
    function.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int64, ctypes.c_int64]
    function.restype = ctypes.c_int
    return cast(Callable[[int, int, int, int], int], function)


@functools.cache
def native_extension() -> Optional[ModuleType]:
    """The module of :data:`_EXTENSION_SOURCE` (``copy``, ``refresh``, ``read_dense``): compiled once
    and cached; ``None`` where the layout check failed, without Python's headers (``Python.h``) or a C
    compiler, or when it does not build or load (the ctypes paths then do its work)."""
    if _WORD != 8 or not fast_path_works():
        return None
    return _load_extension(_OFFSETS)


def _load_extension(offsets: Dict[str, int]) -> Optional[ModuleType]:
    """:data:`_EXTENSION_SOURCE` for the DM layout ``offsets`` built against this Python's headers and
    imported from the cache (``None`` when that fails: the callers fall back)."""
    import importlib.machinery
    import importlib.util
    import sysconfig
    from pathlib import Path

    from ..codegen import compiled_c_source

    include = sysconfig.get_paths().get("include")
    if not include or not (Path(include) / "Python.h").exists():
        return None
    library = compiled_c_source(_EXTENSION, _EXTENSION_SOURCE % dict(offsets, module=_EXTENSION),
                                flags=(f"-I{include}",))
    if library is None:
        return None
    try:
        loader = importlib.machinery.ExtensionFileLoader(_EXTENSION, str(library))
        spec = importlib.util.spec_from_file_location(_EXTENSION, str(library), loader=loader)
        if spec is None:
            return None
        module = importlib.util.module_from_spec(spec)
        loader.exec_module(module)
    except (ImportError, OSError):
        return None
    return module


@functools.lru_cache(maxsize=64)
def _doubles(k: int) -> Any:
    """The ctypes array type of ``k`` doubles (making one costs more than the copy)."""
    return ctypes.c_double * k
