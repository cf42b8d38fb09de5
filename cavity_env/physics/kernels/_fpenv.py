"""Flush-to-zero for the kernels' own duration: read and write the x86 MXCSR register from numba code.

Why: a damped run that decays towards rest drives velocities to ~1e-310, where every x86 operation on
a denormal takes a slow microcode path (RK4 ran 2.4x slower, MEASURED.md). Setting FTZ (results that
would be denormal become 0) and DAZ (denormal inputs read as 0) removes that path. MXCSR is per-thread
state, so a kernel sets it on each thread it runs on and restores the caller's value before returning:
NumPy and the rest of the process keep IEEE gradual underflow. On other machines both are no-ops.
"""

from __future__ import annotations

import platform
from typing import Any

import numpy as np
from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

X86 = platform.machine().lower() in ("x86_64", "amd64", "i386", "i686")
"""True where MXCSR exists (SSE)."""

FTZ_DAZ = np.uint32(0x8040)
"""MXCSR bits: 15 flush-to-zero, 6 denormals-are-zero."""


def _mxcsr_call(builder: Any, name: str, slot: Any) -> None:
    i8p = ir.PointerType(ir.IntType(8))
    fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), [i8p]), name)
    builder.call(fn, [builder.bitcast(slot, i8p)])


def _get_mxcsr(typingctx: Any) -> Any:
    """This thread's MXCSR (0 where there is none)."""

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        i32 = ir.IntType(32)
        if not X86:
            return ir.Constant(i32, 0)
        slot = cgutils.alloca_once(builder, i32)
        _mxcsr_call(builder, "llvm.x86.sse.stmxcsr", slot)
        return builder.load(slot)

    return types.uint32(), codegen


def _set_mxcsr(typingctx: Any, value: Any) -> Any:
    """Set this thread's MXCSR to ``value`` (a no-op where there is none)."""

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        if X86:
            _mxcsr_call(builder, "llvm.x86.sse.ldmxcsr", cgutils.alloca_once_value(builder, args[0]))
        return context.get_dummy_value()

    return types.none(types.uint32), codegen


# Typed as Any: mypy would read the numba call signature as the typing function's.
get_mxcsr: Any = intrinsic(_get_mxcsr)
"""``get_mxcsr() -> uint32`` in numba code: this thread's MXCSR (0 where there is none)."""
set_mxcsr: Any = intrinsic(_set_mxcsr)
"""``set_mxcsr(value: uint32)`` in numba code: set this thread's MXCSR (a no-op where there is none)."""
