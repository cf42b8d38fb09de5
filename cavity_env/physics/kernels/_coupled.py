"""Contact inside the fused kernel's force evaluation: the contact tuple and the per-stage call.

A model with tools or planes passes the fused kernel (:mod:`cavity_env.physics.kernels._core`) a
*contact tuple* (indexed by the constants below); a model without contact passes ``None``, and numba
prunes every contact branch from that specialisation at compile time, so it runs the code it ran
before contact existed. Per stage, after the internal forces, :func:`add_contact` adds the planes'
forces and the tools' (with the tips at the stage's time) into the stage force, through the per-env
queries of :mod:`cavity_env.physics.kernels._contact`. One environment at a time, in its ``(N, 3)``
rows: the one-lane layout's own rows (:func:`env_stage`), or each lane of a lanes chunk as a strided
view (:func:`lanes_contact`).

Batch-level tuple (:meth:`cavity_env.physics.kernels.Prepared.contact_tuple`, flat): switches (tools,
planes), plane points, normals and law, contact topology, tools and their law, tips at the start of
the advance and tool velocities (B, T, 3), the step ``(h, h / 2)`` in float64, and per-thread work
arrays (scratch with a leading slot axis, tips at the stage time, the tools' force, torque and
penetration). :func:`env_contact` slices it for environment ``b`` on slot ``s``.
"""

from __future__ import annotations

from typing import Any

import numba as nb

from cavity_env.physics.kernels._contact import (
    BORROWED,
    lanes_displacement,
    plane_contact_env,
    plane_contact_lanes,
    tool_contact_env,
)

OPTIONS: dict[str, Any] = {"cache": True, "error_model": "numpy"}
"""As the other kernels: no fastmath (see :data:`cavity_env.physics.kernels._core.OPTIONS`)."""

# The environment's tuple (env_contact): topology, tools and scratch nested as the queries take them.
(
    FLAGS,
    P_POINT,
    P_NORMAL,
    P_LAW,
    TOPO,
    TOOLS,
    T_LAW,
    TIP0,
    TOOL_V,
    TSTEP,
    SCRATCH,
    TIP,
    T_FORCE,
    T_TORQUE,
    T_PEN,
) = range(15)
HAS_TOOLS, HAS_PLANES = 0, 1
# The batch's tuple is flat (numba's parallel loops take no nested tuples of arrays): the same entries
# with the topology (12 arrays), the tools (3) and the scratch (11, each with a leading slot axis)
# spliced in.
# Batch slots: 0-3 as above, 4-15 topology, 16-18 tools, 19 their law, 20 tips at the start (B, T, 3),
# 21 tool velocities (B, T, 3), 22 the step, 23-43 scratch (``_contact.make_scratch``, slot axis
# first), 44-47 tips at the stage time, tool force, torque (slots, T, 3) and penetration (slots, T),
# 48-56 the broad phase's cache (scratch entries X_REF to F_LONG) with an environment axis first (last
# for X_REF, (N, 3, B), so that a lanes chunk reads its lanes' reference states contiguously): each
# environment keeps its own lists from call to call and from lane to lane; 57 per-slot lane scratch
# (slots, 2, MAX_LANES) float64.
B_LENGTH = 58
B_X_REF = 48
"""The per-env reference states' index in the batch's tuple (the first per-env cache entry)."""
LANE_WORK = 57
B_TSTEP = 22
"""The step's index in the batch's tuple."""
CACHE_FIRST, CACHE_STOP = 11, 20
"""The scratch entries (``_contact.make_scratch``) that are kept per environment."""


@nb.njit(**BORROWED)  # type: ignore[misc]
def env_contact(c, b, s):  # type: ignore[no-untyped-def]
    """The contact tuple of environment ``b`` (its tips, velocities and broad-phase cache) on slot ``s``
    (its work arrays), from the batch's flat tuple ``c``.

    Runtime off like :func:`add_contact`, and only for callers with the runtime off (:func:`env_stage`,
    :func:`lanes_contact`): its views carry no references, and a caller with the runtime on would
    release references that were never taken.
    """
    # Literal indices: a heterogeneous tuple takes no computed ones.
    topo = (c[4], c[5], c[6], c[7], c[8], c[9], c[10], c[11], c[12], c[13], c[14], c[15])
    scratch = (
        c[23][s],
        c[24][s],
        c[25][s],
        c[26][s],
        c[27][s],
        c[28][s],
        c[29][s],
        c[30][s],
        c[31][s],
        c[32][s],
        c[33][s],
        c[48][:, :, b],
        c[49][b],
        c[50][b],
        c[51][b],
        c[52][b],
        c[53][b],
        c[54][b],
        c[55][b],
        c[56][b],
        c[43][s],
    )
    return (
        c[FLAGS],
        c[P_POINT],
        c[P_NORMAL],
        c[P_LAW],
        topo,
        (c[16], c[17], c[18]),
        c[19],
        c[20][b],
        c[21][b],
        c[B_TSTEP],
        scratch,
        c[44][s],
        c[45][s],
        c[46][s],
        c[47][s],
    )


@nb.njit(**BORROWED)  # type: ignore[misc]
def add_contact(x, v, c, t, force):  # type: ignore[no-untyped-def]
    """Add the contact forces of one environment at time ``t`` s into ``force``.

    ``x``, ``v``, ``force``: (N, 3) rows (views of the one-lane layout's (N, 3, 1) arrays, made once
    by the caller, or one lane of a lanes chunk); ``c`` from :func:`env_contact`. The tips are
    ``tip0 + t * tool_v``, the reference's expression, so both evaluate the same poses to the bit.
    Compiled without reference counting (:data:`cavity_env.physics.kernels._contact.BORROWED`)."""
    if c[FLAGS][HAS_PLANES]:
        plane_contact_env(x, v, c[P_POINT], c[P_NORMAL], c[P_LAW], force)
    add_tools(x, v, c, t, force, -1.0)


@nb.njit(**BORROWED)  # type: ignore[misc]
def add_tools(x, v, c, t, force, measured):  # type: ignore[no-untyped-def]
    """The tools' part of :func:`add_contact` (nothing for a model without tools); ``measured``: the
    environment's largest vertex displacement from its broad-phase reference state, or negative
    (``_contact.tool_contact_env``)."""
    if c[FLAGS][HAS_TOOLS]:
        tip, tip0, tool_v = c[TIP], c[TIP0], c[TOOL_V]
        for i in range(tip0.shape[0]):  # the work array has spare rows
            for k in range(3):
                tip[i, k] = tip0[i, k] + t * tool_v[i, k]
        tool_contact_env(
            x,
            v,
            tip,
            tool_v,
            c[TOPO],
            c[TOOLS],
            c[T_LAW],
            c[SCRATCH],
            force,
            c[T_FORCE],
            c[T_TORQUE],
            c[T_PEN],
            measured,
        )


@nb.njit(**BORROWED)  # type: ignore[misc]
def env_stage(x, v, c, b, slot, t, force):  # type: ignore[no-untyped-def]
    """Add the contact forces of environment ``b`` (its ``(N, 3)`` rows ``x``, ``v``, ``force``) at
    time ``t`` s, on thread slot ``slot``, from the batch's tuple ``c``."""
    add_contact(x, v, env_contact(c, b, slot), t, force)


@nb.njit(**BORROWED)  # type: ignore[misc]
def lanes_contact(x, v, c, first, count, slot, t, force):  # type: ignore[no-untyped-def]
    """Add the contact forces of lanes ``0 .. count - 1`` of a lanes chunk (N, 3, L), environments
    ``first, ...``, at time ``t`` s into ``force`` (N, 3, L).

    The passes over every vertex run across lanes at once: the planes' screen
    (:func:`~cavity_env.physics.kernels._contact.plane_contact_lanes`) and the tools' displacement
    bound (:func:`~cavity_env.physics.kernels._contact.lanes_displacement`); then each lane's tools,
    its ``(N, 3)`` rows as strided views (no copy), through the one-lane layout's queries. Per lane that
    is the same arithmetic on the same values in the same order (planes, then tools), so the same bits.
    """
    work = c[LANE_WORK][slot]
    if c[FLAGS][HAS_PLANES]:
        plane_contact_lanes(x, v, c[P_POINT], c[P_NORMAL], c[P_LAW], count, force, work[0])
    if c[FLAGS][HAS_TOOLS]:
        disp = work[1]
        lanes_displacement(x, c[B_X_REF], first, count, disp)
        for lane in range(count):
            env = env_contact(c, first + lane, slot)
            add_tools(x[:, :, lane], v[:, :, lane], env, t, force[:, :, lane], disp[lane])
