"""Fast access to LAMMPS data: the neighbour list and per-atom arrays from compiled code.

The library call ``lammps_neighlist_element_neighbors`` returns one atom's
neighbours at a time; calling it from Python for every atom costs tens of
milliseconds for 700 atoms (about 60 ms; docs/lammps_engine.md, "Neighbour list
from Python").  Here a numba loop calls the C
function through its address and copies the neighbour pages out, so reading
the whole list costs microseconds.  Addresses are arguments, not globals, so
the compiled loops are cached on disk like the native kernel.

:class:`LammpsPointers` fetches the raw addresses of per-atom arrays and
computes with a handful of plain ctypes calls (the ``lammps`` module's own
wrappers build numpy views with several calls each, which adds up at one
evaluation per Gauss point).
"""

from __future__ import annotations

import ctypes

import numpy as np
from llvmlite import ir
from numba import carray, njit, types
from numba.extending import intrinsic

#: LAMMPS stores special-bond bits in the top bits of a neighbour index
NEIGHMASK = 0x1FFFFFFF


def _pointer_cast(target):
    """An intrinsic reinterpreting an integer address as a ``target*`` (for ``numba.carray``)."""

    @intrinsic
    def cast(typingctx, address):
        sig = types.CPointer(target)(types.intp)

        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], context.get_value_type(types.CPointer(target)))

        return sig, codegen

    return cast


_int32_pointer = _pointer_cast(types.int32)  # int*
_float64_pointer = _pointer_cast(types.float64)  # double*
_intp_pointer = _pointer_cast(types.intp)  # a pointer-sized integer, e.g. double** entries


@njit(cache=True)
def positions_view(x_address, n):
    """The ``(n, 3)`` position array behind LAMMPS's ``double **x`` at ``x_address``."""
    first = carray(_intp_pointer(x_address), (1,))[0]
    return carray(_float64_pointer(first), (n, 3))


@njit(cache=True)
def ids_view(id_address, n):
    """The ``(n,)`` atom-id array (32-bit tagint) at ``id_address``."""
    return carray(_int32_pointer(id_address), (n,))


@intrinsic
def _element_neighbors(typingctx, fn, handle, idx, element, p_iatom, p_count, p_where):
    """Call ``void lammps_neighlist_element_neighbors(void*, int, int, int*, int*, int**)``.

    Every argument is an integer; ``fn`` is the function's address.
    """
    sig = types.void(*([types.intp] * 7))

    def codegen(context, builder, signature, args):
        fn_addr, h, i, e, pi, pn, pw = args
        vp = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [vp, i32, i32, vp, vp, vp])
        call = builder.inttoptr(fn_addr, fnty.as_pointer())
        ptrs = [builder.inttoptr(v, vp) for v in (h, pi, pn, pw)]
        builder.call(call, [ptrs[0], builder.trunc(i, i32), builder.trunc(e, i32), *ptrs[1:]])
        return context.get_dummy_value()

    return sig, codegen


@njit(cache=True)
def _read_list(fn, handle, idx, n_elements):
    iatom = np.zeros(n_elements, np.int32)
    count = np.zeros(n_elements, np.int32)
    where = np.zeros(n_elements, np.intp)
    out_i = np.zeros(1, np.int32)
    out_n = np.zeros(1, np.int32)
    out_p = np.zeros(1, np.intp)
    total = 0
    for k in range(n_elements):
        _element_neighbors(
            fn, handle, idx, k, out_i.ctypes.data, out_n.ctypes.data, out_p.ctypes.data
        )
        iatom[k] = out_i[0]
        count[k] = out_n[0]
        where[k] = out_p[0]
        total += out_n[0]
    ii = np.empty(total, np.int64)
    jj = np.empty(total, np.int64)
    pos = 0
    for k in range(n_elements):
        if count[k] == 0:
            continue
        neigh = carray(_int32_pointer(where[k]), (count[k],))
        for m in range(count[k]):
            ii[pos] = iatom[k]
            jj[pos] = neigh[m] & NEIGHMASK
            pos += 1
    return ii, jj


def neighbour_pairs(lmp, list_index: int) -> tuple[np.ndarray, np.ndarray]:
    """All (i, j) entries of LAMMPS neighbour list ``list_index``, in list order.

    Parameters
    ----------
    lmp : lammps.lammps
    list_index : int
        From ``lmp.find_pair_neighlist(...)``.

    Returns
    -------
    i, j : ndarray (K,) int64
        Local atom indices; ``j >= nlocal`` is a ghost atom.
    """
    n_elements = lmp.lib.lammps_neighlist_num_elements(lmp.lmp, list_index)
    if n_elements < 0:
        raise ValueError(f"no LAMMPS neighbour list {list_index}")
    fn = ctypes.cast(lmp.lib.lammps_neighlist_element_neighbors, ctypes.c_void_p).value
    return _read_list(fn, lmp.lmp.value, list_index, n_elements)


_VOIDP_2 = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_void_p, ctypes.c_char_p)
_VOIDP_4 = ctypes.CFUNCTYPE(
    ctypes.c_void_p, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_int
)


class LammpsPointers:
    """Raw addresses in one LAMMPS instance, with private ctypes prototypes.

    Private prototypes, because the ``lammps`` module changes the ``restype``
    of the shared library functions on every call of its own wrappers.
    """

    def __init__(self, lmp):
        lib = lmp.lib
        self.handle = lmp.lmp.value
        self.neighbours_fn = ctypes.cast(
            lib.lammps_neighlist_element_neighbors, ctypes.c_void_p
        ).value
        self._num_elements = lib.lammps_neighlist_num_elements
        self._lmp = lmp.lmp
        self._atom = _VOIDP_2(ctypes.cast(lib.lammps_extract_atom, ctypes.c_void_p).value)
        self._global = _VOIDP_2(ctypes.cast(lib.lammps_extract_global, ctypes.c_void_p).value)
        self._compute = _VOIDP_4(ctypes.cast(lib.lammps_extract_compute, ctypes.c_void_p).value)

    def atom(self, name: bytes) -> int:
        """Address returned by ``lammps_extract_atom`` (``double**`` for x, ``int*`` for id)."""
        return self._atom(self.handle, name)

    def global_int(self, name: bytes) -> int:
        """An ``int`` global such as ``nghost``."""
        return ctypes.c_int.from_address(self._global(self.handle, name)).value

    def compute_vector(self, compute_id: bytes, length: int) -> np.ndarray:
        """A copy of a global compute vector (invoking the compute if needed)."""
        address = self._compute(self.handle, compute_id, 0, 1)
        return np.frombuffer((ctypes.c_double * length).from_address(address)).copy()

    def num_elements(self, list_index: int) -> int:
        return self._num_elements(self._lmp, list_index)
