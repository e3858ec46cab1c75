"""Raw-pointer helpers for the compiled flight path (numba intrinsics, MjData field addresses).

The compiled control callback is a numba ``cfunc`` with MuJoCo's signature
``void(const mjModel*, mjData*)``; it finds its arrays through a table of addresses (the
*slot*, :mod:`uav_mj.fastpath`). These intrinsics turn an ``int64`` address back into a typed
pointer that ``numba.carray`` can view. Nothing here allocates or calls Python.
"""

from __future__ import annotations

import ctypes

import mujoco
import numpy as np
from llvmlite import ir as llvm_ir
from numba import types
from numba.extending import intrinsic


def _pointer_intrinsic(elem: types.Type):
    @intrinsic
    def to_ptr(typingctx, addr):
        sig = types.CPointer(elem)(types.int64)

        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], context.get_value_type(types.CPointer(elem)))

        return sig, codegen

    return to_ptr


ptr_f64 = _pointer_intrinsic(types.float64)
ptr_i64 = _pointer_intrinsic(types.int64)
ptr_i32 = _pointer_intrinsic(types.int32)
ptr_i8 = _pointer_intrinsic(types.int8)


#: The external symbol a cached callback reads its slot table's address from (see
#: :func:`slot_symbol_address`); defined per process with ``llvmlite.binding.add_symbol``.
SLOT_SYMBOL = "uav_mj_slot_table"


@intrinsic
def slot_symbol_address(typingctx):
    """Address of the process's slot table, through an *external* LLVM symbol.

    Machine code that embeds a Python object's address cannot be cached (the address changes
    with every process). Code that references an undeclared external symbol can: the loader
    resolves it when the cached object code is linked into this process, to whatever address
    ``llvmlite.binding.add_symbol(SLOT_SYMBOL, ...)`` registered.
    """
    sig = types.int64()

    def codegen(context, builder, signature, args):
        mod = builder.module
        gv = mod.globals.get(SLOT_SYMBOL)
        if gv is None:
            gv = llvm_ir.GlobalVariable(mod, llvm_ir.IntType(64), name=SLOT_SYMBOL)
            gv.linkage = "external"
        return builder.ptrtoint(gv, llvm_ir.IntType(64))

    return sig, codegen


def address(a: np.ndarray) -> int:
    """Address of a C-contiguous array's first element (the array must outlive its use)."""
    if not a.flags.c_contiguous:
        raise ValueError("the compiled path needs C-contiguous arrays")
    return int(a.ctypes.data)


#: What the compiled callback assumes about MuJoCo's C structs, per release line it was checked
#: on: the byte offset of ``mjData.time`` (which the bindings expose as a value, not an array)
#: and that ``mjWarningStat`` is ``{int lastinfo; int number;}`` (the callback reads
#: ``warning[i].number`` with a stride of two int32). The offset moves between minors (4.0: 160648,
#: 4.1: 160656), so a release line not listed here is not flown by the compiled callback: the
#: flight says so in one line and runs the Python callback. Adding a line: run
#: ``python -m uav_mj._native``, which prints the offsets it finds, and check the struct in
#: ``mjdata.h`` of that release.
KNOWN_LAYOUTS: dict[tuple[int, int], int] = {
    (4, 0): 160648,
    (4, 1): 160656,
}

_TIME_OFFSET: int | None = None


def mujoco_release() -> tuple[int, int, int]:
    """(major, minor, patch) of the MuJoCo library that is loaded (not the wheel's metadata)."""
    v = int(mujoco.mj_version())  # e.g. 4001000 for 4.1.0
    return v // 1_000_000, (v // 1_000) % 1_000, v % 1_000


def layout_problem(d: mujoco.MjData) -> str | None:
    """Why the compiled callback must not read this MuJoCo's structs (None: it may).

    Checks the release line against :data:`KNOWN_LAYOUTS`, then checks the layout itself: the
    warning counters' stride and order, and that the search of :func:`time_address` finds
    ``time`` where the table says. Nothing here reads outside ``d``'s header.
    """
    major, minor, patch = mujoco_release()
    known = KNOWN_LAYOUTS.get((major, minor))
    if known is None:
        lines = ", ".join(f"{a}.{b}" for a, b in KNOWN_LAYOUTS)
        return (f"MuJoCo {major}.{minor}.{patch} is not a release whose mjData layout the "
                f"compiled callback was checked on ({lines})")
    wn, wl = d.warning.number, d.warning.lastinfo
    if wn.strides != (8,) or int(wn.ctypes.data) - int(wl.ctypes.data) != 4:
        return (f"MuJoCo {major}.{minor}.{patch}: mjWarningStat is not {{int lastinfo; int "
                "number;}}, which the compiled callback reads")
    try:
        found = time_address(d) - int(d._address)
    except RuntimeError as exc:
        return f"MuJoCo {major}.{minor}.{patch}: {exc}"
    if found != known:
        return (f"MuJoCo {major}.{minor}.{patch}: mjData.time found at byte {found}, not at "
                f"{known} as for the {major}.{minor} line")
    return None


def time_address(d: mujoco.MjData) -> int:
    """Address of ``mjData.time``.

    The Python bindings expose ``time`` as a value, not an array, so its offset inside the
    struct is found once per process: write a sentinel into ``d.time`` and look for it among the
    struct's leading words, which end at the ``qpos`` pointer (a field declared after ``time``
    in ``mjdata.h``). The search never reads past that pointer, so it stays inside the struct.
    :func:`layout_problem` checks the offset against :data:`KNOWN_LAYOUTS` before any flight
    uses it.
    """
    global _TIME_OFFSET
    base = int(d._address)
    if _TIME_OFFSET is None:
        qpos_ptr = int(d.qpos.ctypes.data)
        saved = d.time
        try:
            words = (ctypes.c_uint64 * 1).from_address
            limit = 1 << 16  # words; mjData's header (stats, timers) is far smaller
            end = None
            for i in range(limit):
                if words(base + 8 * i)[0] == qpos_ptr:
                    end = i
                    break
            if end is None:
                raise RuntimeError("cannot locate mjData.qpos inside the struct")
            hits = []
            for sentinel in (1234567.890625, 7654321.015625):
                d.time = sentinel
                bits = np.float64(sentinel).view(np.uint64)
                hits.append({i for i in range(end) if words(base + 8 * i)[0] == bits})
            both = hits[0] & hits[1]
            if len(both) != 1:
                raise RuntimeError("cannot locate mjData.time inside the struct")
            _TIME_OFFSET = 8 * both.pop()
        finally:
            d.time = saved
    return base + _TIME_OFFSET


if __name__ == "__main__":  # prints what KNOWN_LAYOUTS needs for the installed MuJoCo
    _m = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><freejoint/><geom size='.1'/></body></worldbody></mujoco>")
    _d = mujoco.MjData(_m)
    print(f"MuJoCo {'.'.join(map(str, mujoco_release()))}: mjData.time at byte "
          f"{time_address(_d) - int(_d._address)}; check: {layout_problem(_d) or 'known layout'}")
