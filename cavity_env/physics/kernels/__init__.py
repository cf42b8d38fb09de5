"""Fused numba kernels: the fast backend of :class:`cavity_env.physics.Simulator`.

:class:`Prepared` holds a model's arrays in the kernel's dtype and layout (and reusable scratch); its
owner keeps it (a :class:`~cavity_env.physics.Simulator` builds one per model, once): there is no
module-level cache. :func:`advance` runs ``substeps`` fixed steps of explicit Euler, semi-implicit
Euler or RK4 on a batch in place, in one call into compiled code; :func:`forces` returns the kernel's
total force so tests can hold it against :func:`cavity_env.physics.forces.total_force`;
:func:`inspect` reads a batch once for the divergence guard's measures and the shape and volume
diagnostics (:func:`cavity_env.physics.inspect_state`). Each takes a :class:`Prepared` or a
:class:`~cavity_env.physics.Model` (then it prepares the arrays for that call only).

Force terms, update formulas, constants rounded to the model dtype and the ``SHAPE_DAMPING_EPS``
convention are the reference's; only the order of floating-point sums differs (round-off).

Contact (a model with tools or planes): every stage's force evaluation adds the planes' and the tools'
contact through the compiled queries of :mod:`cavity_env.physics.kernels._contact`, with the tips at
the stage's time (:mod:`cavity_env.physics.kernels._coupled`); :func:`sense` reads the contact on each
tool. Contact models take either layout: the internal forces vectorise across lanes as without
contact, and the contact query, which walks features by index and has nothing to vectorise, runs lane
by lane on strided views of the chunk's rows. Each environment keeps its own broad-phase cache
(:meth:`Prepared.contact_cache`), from stage to stage and from call to call. A model without contact
compiles and runs exactly the code it did before contact existed.

Layout (measured on 2 cores, ``benchmarks/results/physics.md``; :func:`layout` tells which one a batch
gets):

- **scalar**: one environment at a time in the caller's ``(N, 3)`` rows, one serial edge loop that
  computes each spring once and scatters it to both ends. Small batches spread whole environments over
  numba's threads (threads inside one environment's edge loop lose below ~2,500 vertices).
- **lanes**: from ``MIN_LANES`` environments per thread, each thread copies a chunk of up to
  ``MAX_LANES`` environments into ``(N, 3, L)`` buffers, environment innermost, so the edge loop's
  loads are contiguous across environments and LLVM vectorises it.

Both layouts run the same arithmetic in the same order, so a batch equals its single runs bit for bit.
Threads: numba's count (``NUMBA_NUM_THREADS`` at start-up, :func:`numba.set_num_threads` later). On a
machine shared with other CPU-bound jobs a parallel call waits for every thread to get a CPU (with the
OpenMP layer's spinning, measured stalls of 10 ms and worse per call); ``NUMBA_NUM_THREADS=1`` or
``OMP_WAIT_POLICY=PASSIVE`` avoid that. Denormals: see :mod:`cavity_env.physics.kernels._fpenv`
(``flush_denormals``, on by default). Compilation is lazy (first call per dtype and layout) and cached
on disk (``cache=True``).

Where the time goes (642 vertices, float64, one thread): the scalar edge loop costs ~6 ns per edge,
about 45 instructions with a square root and a division; vectorising across edges would need gathers,
which LLVM declines on this CPU (and which are slow there since the Downfall microcode fix). The flat
per-vertex loops are bound by L2 bandwidth (~120 bytes per value per RK stage). The lanes layout
vectorises the edge loop across environments (~3 ns per environment-edge at 16 lanes) but moves L
times the data per pass. float32 halves the bytes and doubles the vector width.
"""

from __future__ import annotations

from functools import cached_property
from types import SimpleNamespace
from typing import Any, cast

import numba as nb
import numpy as np

from cavity_env.arrays import FloatArray
from cavity_env.physics.contact import ContactTopology, ToolContact
from cavity_env.physics.forces import SHAPE_DAMPING_EPS
from cavity_env.physics.kernels import _cache, _contact, _core, _coupled, _inspect
from cavity_env.physics.kernels._notice import notify_compile
from cavity_env.physics.model import Model

_cache.register()  # no-op: importing _cache (first, above) registered numba's kernel-cache locators

SCHEMES = {"explicit_euler": 0, "semi_implicit_euler": 1, "rk4": 2}
"""Integrators the kernel implements, by name -> scheme code."""

FLUSH_DENORMALS = True
"""Default of ``advance(..., flush_denormals=)``: FTZ/DAZ while the kernel runs (x86; a no-op elsewhere)."""

SPARE_TOOL_ROWS = 8
"""Unused rows after each thread's per-tool work rows (>= 64 bytes for the narrowest, 8-byte rows)."""

MIN_LANES = 16
"""Environments per thread from which the lanes layout pays (below, LLVM's vector body is not entered)."""

MAX_LANES = 32
"""Most environments per lanes chunk: more lanes grow the buffers without a faster edge loop."""

CHUNK_BYTES = 5 * 2**19
"""Working-set budget of one lanes chunk (2.5 MiB, about one core's L2 where this was measured): the
flat per-vertex loops are bound by cache bandwidth, so a chunk that spills to L3 runs them ~2.5x slower.
A mesh too large for ``MAX_LANES`` lanes in budget gets ``MIN_LANES`` (its edge loop still gains)."""


class Prepared:
    """Model arrays in the kernel's dtype and layout, built once per model; scratch reused across calls."""

    def __init__(self, model: Model) -> None:
        if model.terms.bending:
            raise ValueError(
                "the fast kernel has no bending term: run a model with [terms] bending on backend 'numpy'"
                " (backend 'auto' picks it)"
            )
        self.model = model
        dt = model.float_dtype
        terms = model.terms
        if model.n_vertices >= 2**32:
            raise ValueError("kernels: more than 2**32 vertices")
        # Unsigned indices: numba emits no negative-index wrap-around code for them.
        self.topo = (
            np.ascontiguousarray(model.edges[:, 0], dtype=np.uint32),
            np.ascontiguousarray(model.edges[:, 1], dtype=np.uint32),
            np.ascontiguousarray(model.rest_length, dtype=dt),
            np.ascontiguousarray(model.faces, dtype=np.uint32),
        )
        # Constants rounded to the model dtype, as NumPy rounds the reference's Python scalars.
        consts = (model.ks, model.kd, -model.ks_shape, model.kd_shape, -model.gamma, -model.bulk_modulus_pa)
        target = model.target_volume if terms.volume else 1.0
        eps_length = SHAPE_DAMPING_EPS * model.bounding_radius
        self.par = np.array([*consts, target, eps_length, 1.0 / 6.0, 1.0, 0.0], dtype=dt)
        # The vertex pass of _core.add_internal takes eq. 3 (and eq. 1 with per-vertex gamma) where the
        # constants vary per vertex; the paper's constants keep their flat-loop terms (which read the
        # shape-matched virtual nodes from a buffer where the anchors move).
        shape_pass = terms.shape_springs and model.vertex_scale is not None
        gamma_pass = terms.node_damping and model.vertex_scale is not None
        shape_damping = terms.shape_springs and model.kd_shape > 0.0
        switches = [
            terms.surface_springs,
            terms.shape_springs and not shape_pass,
            shape_damping and not shape_pass,
            terms.node_damping and not gamma_pass,
            terms.volume,
        ]
        vertex_pass = [
            shape_pass,
            gamma_pass,
            terms.shape_springs and model.anchor != "world",
            shape_damping and shape_pass,
        ]
        # Switch 5 says whether a constant force (external or gravity) is added.
        self.flags = {
            has_f: np.array([*switches, has_f or terms.gravity, *vertex_pass], dtype=np.bool_)
            for has_f in (False, True)
        }
        n, e = model.n_vertices, model.n_edges
        # Per-item constants in the model dtype: the scalars themselves, rounded as par rounds them,
        # where the model has no factors (so the edge loop's arithmetic is the paper model's, bit for bit).
        edge_k = np.empty((e, 2), dtype=dt)
        edge_k[:, 0] = model.edge_ks
        edge_k[:, 1] = model.edge_kd
        vert_k = np.empty((n, 3), dtype=dt)
        vert_k[:, 0] = -np.asarray(model.vertex_ks_shape, dtype=dt)
        vert_k[:, 1] = model.vertex_kd_shape
        vert_k[:, 2] = -np.asarray(model.vertex_gamma, dtype=dt)
        # The fit's arrays, each with one more row: the offsets' weighted sum (zero but for round-off)
        # and the weights' sum, so that the kernel's fit makes one pass (see _anchor.fit_goal).
        w = np.asarray(model.anchor_weights, dtype=np.float64)
        p = np.asarray(model.rest_offsets, dtype=np.float64)
        self.per_item = (
            edge_k,
            vert_k,
            np.ascontiguousarray(np.vstack([p, w @ p])),
            np.ascontiguousarray(np.append(w, w.sum())),
        )
        mg = model.mass[:, None] * np.asarray(model.gravity, dtype=dt)
        self.mg = np.ascontiguousarray(mg if terms.gravity else np.zeros_like(mg), dtype=dt)
        self.rest = np.ascontiguousarray(model.rest_positions, dtype=dt)
        self.inv_mass3 = np.ascontiguousarray(np.repeat(model.inv_mass[:, None], 3, axis=1), dtype=dt)
        self.no_force = np.zeros((1, 1, 3), dtype=dt)
        self.dtype = dt
        # The inspection's float64 copies.
        self.inspect_args = (
            self.topo[0],
            self.topo[1],
            np.ascontiguousarray(model.rest_length, dtype=np.float64),
            self.topo[3],
            np.ascontiguousarray(model.rest_positions, dtype=np.float64),
        )
        self._lane_data: dict[int, tuple[FloatArray, FloatArray]] = {}
        self._scratch: dict[tuple[int, int], tuple[FloatArray, FloatArray]] = {}
        self._steps: tuple[float, FloatArray] = (float("nan"), np.zeros(4, dtype=dt))
        self._contact_scratch: dict[int, tuple[Any, ...]] = {}
        self._contact_cache: dict[int, tuple[Any, ...]] = {}

    @cached_property
    def contact_static(self) -> tuple[Any, ...]:
        """The model's contact arrays as the kernel reads them (``_coupled``'s first seven entries);
        empty stand-ins for what the model lacks (tools or planes), so one specialisation serves all."""
        model = self.model
        flags = np.array([model.tools is not None, model.planes is not None], dtype=np.bool_)
        if model.planes is not None:
            planes = (model.planes.point_m, model.planes.normal, model.planes.law.as_array())
        else:
            planes = (np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(5))
        if model.tools is not None:
            topo = _contact.pack_topology(model.contact_topology)
            tools = _contact.pack_tools(model.tools)
            law = model.tools.law.as_array()
        else:
            empty2, empty1 = np.zeros((0, 3), np.int64), np.zeros(0, np.int64)
            topo = (empty2, empty2, empty2, empty2, np.zeros((0, 2), np.int64), np.zeros((0, 2), np.int64))
            topo += (np.zeros((0, 2), np.int64), np.zeros(1, np.int64), empty1, empty1, np.zeros(1, np.int64))
            topo += (empty1,)
            tools = (np.zeros(0), np.zeros(0), np.zeros((0, 3)))
            law = np.zeros(5)
        return (flags, *planes, topo, tools, law)

    def _one_scratch(self, tool_rows: int) -> tuple[Any, ...]:
        """One ``_contact.make_scratch`` for ``tool_rows`` tools; without tools (never read: the tool
        branch is off), empty arrays of the right kinds."""
        if self.model.tools is not None:
            return _contact.make_scratch(self.model.contact_topology, tool_rows)
        empty = SimpleNamespace(faces=np.zeros((0, 3)), edges=np.zeros((0, 2)), n_vertices=0)
        return _contact.make_scratch(cast(ContactTopology, empty), 1)

    def contact_work(self, slots: int) -> tuple[Any, ...]:
        """Per-thread work arrays of the contact query for ``slots`` threads (kept for the next call):
        the stacked scratch, tips at the stage time, the tools' force, torque and penetration, and the
        lanes layout's per-lane scratch (planes' touch counts, tools' displacement bounds).

        Per-tool rows come with :data:`SPARE_TOOL_ROWS` spare ones, so that no two threads write to one
        cache line (the stage counter and the tools' rows are written on every call).
        """
        if slots not in self._contact_scratch:
            t = self.model.n_tools + SPARE_TOOL_ROWS
            one = self._one_scratch(t)
            scratch = tuple(np.array(np.broadcast_to(a, (slots, *a.shape)), order="C") for a in one)
            self._contact_scratch[slots] = (
                scratch,
                np.zeros((slots, t, 3)),
                np.zeros((slots, t, 3)),
                np.zeros((slots, t, 3)),
                np.zeros((slots, t)),
                np.zeros((slots, 2, MAX_LANES)),
            )
        return self._contact_scratch[slots]

    def contact_cache(self, envs: int) -> tuple[Any, ...]:
        """The broad phase's cache for each of ``envs`` environments (kept for the next call): the
        scratch entries ``_coupled.CACHE_FIRST`` to ``CACHE_STOP`` with an environment axis first, but
        last for the reference states, (N, 3, B), which a lanes chunk reads across its lanes at once.

        Per environment, not per thread: lanes of one chunk take turns on a thread at every stage, and
        an environment's lists stay valid from one call to the next (a cache checks itself, so a reset
        or a new batch simply rebuilds; whatever it holds, the contacts are the same bits).
        """
        if envs not in self._contact_cache:
            if len(self._contact_cache) > 4:  # batch sizes vary rarely; do not hoard memory
                self._contact_cache.clear()
            one = self._one_scratch(self.model.n_tools)
            stacked = [
                np.array(np.broadcast_to(a, (envs, *a.shape)), order="C")
                for a in one[_coupled.CACHE_FIRST : _coupled.CACHE_STOP]
            ]
            stacked[0] = np.ascontiguousarray(np.moveaxis(stacked[0], 0, -1))  # X_REF (N, 3, B)
            self._contact_cache[envs] = tuple(stacked)
        return self._contact_cache[envs]

    def contact_tuple(
        self,
        tool_position: FloatArray | None,
        tool_velocity: FloatArray | None,
        dt: float,
        slots: int,
        envs: int,
    ) -> tuple[Any, ...] | None:
        """The kernel's contact tuple (``_coupled``) for one call on ``envs`` environments, or None for a
        model without contact.

        ``tool_position``, ``tool_velocity``: (B, T, 3) float64, checked by the caller (None without
        tools: empty stand-ins).
        """
        if not self.model.has_contact:
            return None
        if tool_position is None or tool_velocity is None:
            if self.model.tools is not None:
                raise ValueError(
                    f"kernels: the model has {self.model.n_tools} tool(s): tool_position is required"
                )
            tool_position = tool_velocity = np.zeros((envs, 0, 3))
        scratch, *work = self.contact_work(slots)
        flags, point, normal, plane_law, topo, tools, tool_law = self.contact_static
        tstep = np.array([dt, 0.5 * dt])
        out = (flags, point, normal, plane_law, *topo, *tools, tool_law)
        out += (np.ascontiguousarray(tool_position, dtype=np.float64),)
        *work, lane_work = work
        out += (np.ascontiguousarray(tool_velocity, dtype=np.float64), tstep, *scratch, *work)
        out += (*self.contact_cache(envs), lane_work)
        if len(out) != _coupled.B_LENGTH:  # the layout _coupled.env_contact reads by literal index
            raise AssertionError(f"kernels: contact tuple of {len(out)}, expected {_coupled.B_LENGTH}")
        return out

    @cached_property
    def rest_volume6(self) -> float:
        """Six times the rest volume as the inspection sums it, so a volume ratio is exactly 1 at rest.

        On first use, not at construction: a model only ever advanced never compiles the inspection.
        """
        rest_x = np.ascontiguousarray(self.rest[None])
        at_rest = np.empty((1, 5))
        args = (rest_x, np.zeros_like(rest_x), *self.inspect_args, at_rest)
        notify_compile(_inspect.inspect_serial, args, (rest_x.dtype.char,))
        _inspect.inspect_serial(*args)
        return float(at_rest[0, _inspect.VOLUME6])

    def model_tuple(self, lanes: int, has_f: bool) -> tuple[Any, ...]:
        """The kernel's model tuple (see ``_core``) for ``lanes`` lanes."""
        rest, inv_mass = self.lane_data(lanes)
        return (*self.topo, self.par, self.flags[has_f], self.mg, rest, inv_mass, *self.per_item)

    def lane_data(self, lanes: int) -> tuple[FloatArray, FloatArray]:
        """Rest positions and 1/m broadcast to (N, 3, lanes)."""
        if lanes not in self._lane_data:
            shape = (*self.rest.shape, lanes)
            self._lane_data[lanes] = (
                np.ascontiguousarray(np.broadcast_to(self.rest[:, :, None], shape)),
                np.ascontiguousarray(np.broadcast_to(self.inv_mass3[:, :, None], shape)),
            )
        return self._lane_data[lanes]

    def scratch(self, slots: int, lanes: int) -> tuple[FloatArray, FloatArray]:
        """Buffers (slots, 9, N, 3, lanes) and (slots, 5, lanes), kept for the next call."""
        key = (slots, lanes)
        if key not in self._scratch:
            if len(self._scratch) > 4:  # batch sizes vary rarely; do not hoard memory
                self._scratch.clear()
            n = self.rest.shape[0]
            self._scratch[key] = (
                np.zeros((slots, _core.N_BUFFERS, n, 3, lanes), dtype=self.dtype),
                np.zeros((slots, 5, lanes), dtype=self.dtype),
            )
        return self._scratch[key]

    def steps(self, dt: float) -> FloatArray:
        """h, h/2, h/6, 2 in the model dtype; (0.5 * h) and (h / 6.0) are Python floats in the reference."""
        if self._steps[0] != dt:
            self._steps = (dt, np.array([dt, 0.5 * dt, dt / 6.0, 2.0], dtype=self.dtype))
        return self._steps[1]


def prepare(model: Model | Prepared) -> Prepared:
    """``model``'s kernel arrays: a :class:`Prepared` as it is, else a new one for ``model``."""
    return model if isinstance(model, Prepared) else Prepared(model)


def layout(model: Model, batch_size: int, threads: int | None = None) -> tuple[str, int, int]:
    """``(name, chunks, lanes)`` that :func:`advance` uses for ``batch_size`` environments."""
    threads = nb.get_num_threads() if threads is None else threads
    if -(-batch_size // threads) < MIN_LANES:
        return "scalar", min(batch_size, threads), 1
    bytes_per_lane = _core.N_BUFFERS * 3 * model.n_vertices * np.dtype(model.float_dtype).itemsize
    most = MAX_LANES if MAX_LANES * bytes_per_lane <= CHUNK_BYTES else MIN_LANES
    chunks = max(threads, -(-batch_size // most))
    return "lanes", chunks, -(-batch_size // chunks)


def _check(model: Model, x: FloatArray, v: FloatArray, f: FloatArray | None) -> None:
    shape = (x.shape[0], model.n_vertices, 3)
    for name, arr in (("x", x), ("v", v), ("f", f)):
        if arr is None:
            continue
        if arr.shape != shape or arr.dtype != model.float_dtype or not arr.flags.c_contiguous:
            raise ValueError(
                f"kernels: {name} must be C-contiguous {model.dtype} {shape}, got {arr.dtype} {arr.shape}"
            )


def advance(
    model: Model | Prepared,
    x: FloatArray,
    v: FloatArray,
    f: FloatArray | None,
    dt: float,
    substeps: int,
    integrator: str,
    *,
    flush_denormals: bool = FLUSH_DENORMALS,
    tool_position: FloatArray | None = None,
    tool_velocity: FloatArray | None = None,
) -> None:
    """Advance ``x``, ``v`` (B, N, 3) in place by ``substeps`` steps of ``dt`` s under constant ``f``.

    A model with tools needs ``tool_position`` (B, T, 3), m, the tips at the start, and
    ``tool_velocity`` (B, T, 3), m/s, float64: at time ``t`` into the call they are at
    ``tool_position + t * tool_velocity``.
    """
    scheme = SCHEMES.get(integrator)
    if scheme is None:
        raise ValueError(f"kernels: no kernel for integrator {integrator!r}; have {sorted(SCHEMES)}")
    prep = prepare(model)
    model = prep.model
    _check(model, x, v, f)
    if not (x.flags.writeable and v.flags.writeable):
        raise ValueError("kernels: x and v must be writeable")
    tool_position, tool_velocity = _tool_arrays(model, x.shape[0], tool_position, tool_velocity)
    threads = nb.get_num_threads() if x.shape[0] > 1 else 1
    name, chunks, lanes = layout(model, x.shape[0], threads)
    slots = min(chunks, threads)  # buffers per thread, not per chunk: chunks beyond threads queue
    bufs, small = prep.scratch(slots, lanes)
    contact = prep.contact_tuple(tool_position, tool_velocity, float(dt), slots, x.shape[0])
    run = _core.run_parallel if slots > 1 else _core.run_serial
    args = (
        x,
        v,
        prep.no_force if f is None else f,
        f is not None,
        prep.model_tuple(lanes, f is not None),
        scheme,
        prep.steps(float(dt)),
        int(substeps),
        bool(flush_denormals),
        bufs,
        small,
        None if name == "lanes" else 1,
        contact,
    )
    notify_compile(run, args, (x.dtype.char, name, contact is None))
    run(*args)


def _tool_arrays(
    model: Model, batch: int, tool_position: FloatArray | None, tool_velocity: FloatArray | None
) -> tuple[FloatArray | None, FloatArray | None]:
    """The tools' start tips and velocities as C-contiguous (B, T, 3) float64 (None without tools)."""
    if model.tools is None:
        if tool_position is not None or tool_velocity is not None:
            raise ValueError("kernels: tool_position/tool_velocity given, but the model has no tools")
        return None, None
    shape = (batch, model.n_tools, 3)
    if tool_position is None:
        raise ValueError(f"kernels: the model has {model.n_tools} tool(s): tool_position {shape} is required")
    return _c64(tool_position, shape), np.zeros(shape) if tool_velocity is None else _c64(
        tool_velocity, shape
    )


def _c64(a: FloatArray, shape: tuple[int, ...]) -> FloatArray:
    """``a`` as a C-contiguous float64 array of ``shape`` (as it is when it already is one)."""
    if isinstance(a, np.ndarray) and a.dtype == np.float64 and a.shape == shape and a.flags.c_contiguous:
        return a
    return np.ascontiguousarray(np.broadcast_to(np.asarray(a, np.float64), shape))


def forces(
    model: Model | Prepared,
    x: FloatArray,
    v: FloatArray,
    f: FloatArray | None = None,
    *,
    tool_position: FloatArray | None = None,
    tool_velocity: FloatArray | None = None,
) -> FloatArray:
    """Total force (B, N, 3) in N as the kernel computes it (for tests against ``total_force``), with
    the tools (if any) at ``tool_position`` (B, T, 3), m, moving at ``tool_velocity`` (B, T, 3), m/s."""
    prep = prepare(model)
    model = prep.model
    fdt = model.float_dtype
    x = np.ascontiguousarray(x, dtype=fdt)
    v = np.ascontiguousarray(v, dtype=fdt)
    f = None if f is None else np.ascontiguousarray(np.broadcast_to(f, x.shape), dtype=fdt)
    _check(model, x, v, f)
    tool_position, tool_velocity = _tool_arrays(model, x.shape[0], tool_position, tool_velocity)
    bufs, small = prep.scratch(1, 1)
    out = np.empty_like(x)
    args = (
        x,
        v,
        prep.no_force if f is None else f,
        f is not None,
        prep.model_tuple(1, f is not None),
        bufs[0],
        small[0],
        out,
        prep.contact_tuple(tool_position, tool_velocity, 0.0, 1, x.shape[0]),
    )
    notify_compile(_core.forces, args, (x.dtype.char, args[-1] is None))
    _core.forces(*args)
    return out


def sense(
    model: Model | Prepared,
    x: FloatArray,
    v: FloatArray,
    tool_position: FloatArray,
    tool_velocity: FloatArray,
) -> ToolContact:
    """Contact on each tool at ``x``, ``v`` (B, N, 3) with the tips at ``tool_position`` (B, T, 3), m,
    moving at ``tool_velocity`` (B, T, 3), m/s: the compiled twin of
    :func:`cavity_env.physics.contact.tool_contact` on the prepared arrays (one env at a time)."""
    prep = prepare(model)
    model = prep.model
    if model.tools is None:
        raise ValueError("kernels.sense: the model has no tools")
    _check(model, x, v, None)
    p0, tool_v = _tool_arrays(model, x.shape[0], tool_position, tool_velocity)
    b, t = x.shape[0], model.n_tools
    out_f, out_tf = np.zeros(x.shape), np.zeros((b, t, 3))
    out_tt, out_pen = np.zeros((b, t, 3)), np.zeros((b, t))
    _, _, _, _, topo, tools, law = prep.contact_static
    scratch = _core_slot(prep.contact_work(1)[0])
    args = (x, v, p0, tool_v, topo, tools, law, scratch, out_f, out_tf, out_tt, out_pen)
    notify_compile(_contact.tool_contact_batch, args, (x.dtype.char,))
    _contact.tool_contact_batch(*args)
    dtype = np.result_type(x.dtype, np.float32)
    return ToolContact(*(a.astype(dtype, copy=False) for a in (out_f, out_tf, out_tt, out_pen)))


def _core_slot(stacked: tuple[Any, ...]) -> tuple[Any, ...]:
    """Slot 0 of a stacked contact scratch."""
    return tuple(a[0] for a in stacked)


INSPECT_PARALLEL_FROM = 8
"""Environments from which :func:`inspect` spreads them over threads (below, launching costs more)."""


def inspect(model: Model | Prepared, x: FloatArray, v: FloatArray) -> dict[str, FloatArray]:
    """The guard's measures and the shape/volume diagnostics of ``x``, ``v`` (B, N, 3) in one pass.

    Returns float64 (B,) arrays: ``finite`` (1.0 or 0.0), ``max_strain`` (largest ``|L / r - 1|``),
    ``max_displacement`` (largest distance from rest over the bounding radius), ``shape_error`` and
    ``volume_ratio``, as :mod:`cavity_env.physics.inspection` documents them.
    """
    prep = prepare(model)
    model = prep.model
    _check(model, x, v, None)
    out = np.empty((x.shape[0], 5))
    parallel = x.shape[0] >= INSPECT_PARALLEL_FROM and nb.get_num_threads() > 1
    run = _inspect.inspect_parallel if parallel else _inspect.inspect_serial
    args = (x, v, *prep.inspect_args, out)
    notify_compile(run, args, (x.dtype.char,))
    run(*args)
    radius = model.bounding_radius
    return {
        "finite": out[:, _inspect.FINITE],
        "max_strain": out[:, _inspect.MAX_STRAIN],
        "max_displacement": np.sqrt(out[:, _inspect.MAX_DISP2]) / radius,
        "shape_error": np.sqrt(out[:, _inspect.SQ_DISP] / model.n_vertices) / radius,
        "volume_ratio": out[:, _inspect.VOLUME6] / prep.rest_volume6,
    }
