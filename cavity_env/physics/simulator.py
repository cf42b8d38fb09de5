"""The :class:`Simulator`: a model bound once to its step settings; :class:`Control`: what acts on it.

Every caller that advances physics (the envs, goal settling, the experiments, the benchmarks) builds
one :class:`Simulator` from a model and its step settings (integrator and options, ``dt_s``,
``substeps``, backend) and then calls :meth:`Simulator.advance` with a :class:`Control` per control
period, and :meth:`Simulator.inspect` for the guard's verdict and the diagnostics. The simulator owns
the kernel's prepared arrays (:class:`cavity_env.physics.kernels.Prepared`); nothing is cached at
module level.

Contact: a model with tools or planes (:attr:`Model.tools`, :attr:`Model.planes`) has contact in every
force evaluation of every stage, on both backends. The tools are kinematic: a :class:`Control` gives
their tip centres at the start of the advance and a velocity held over it, so at time ``t`` into the
advance they are at ``tool_position + t * tool_velocity``, continuous across substeps and stages
(each stage evaluates contact at its own time). :meth:`Simulator.sense` is the force sensor on the
instruments: the contact force and torque on each tool at a state and the pose the control gives at
the end of the advance. Implicit Euler has no contact Jacobian and refuses models with contact.

``backend="numpy"`` runs the plain reference (:mod:`cavity_env.physics.forces` through a generic
integrator); ``backend="numba"`` runs the fused fast kernel (:mod:`cavity_env.physics.kernels`), which
implements the fixed-step explicit schemes; ``"auto"`` picks the kernel wherever it exists.
``backend="torch"`` runs the same fixed-step schemes on torch tensors
(:mod:`cavity_env.physics.torch_backend`, imported only then; install the ``torch`` extra) on the
simulator's ``device``, converting the NumPy state in and out, so the envs run on it unchanged; its
:meth:`Simulator.inspect` reads the NumPy reference.
:func:`step` is the one-call form for scripts and tests.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from cavity_env.arrays import FloatArray
from cavity_env.physics.contact import ToolContact, tool_contact
from cavity_env.physics.forces import acceleration, tool_motion
from cavity_env.physics.guard import DEFAULT_LIMITS, GuardLimits
from cavity_env.physics.inspection import Inspection, inspect_state
from cavity_env.physics.integrators import (
    DEFAULT_INTEGRATOR,
    INTEGRATORS,
    Dynamics,
    Integrator,
    make_integrator,
)
from cavity_env.physics.model import Model, State

if TYPE_CHECKING:
    from cavity_env.physics.kernels import Prepared

BACKENDS = ("auto", "numpy", "numba", "torch")


def model_dynamics(
    model: Model,
    f_ext: FloatArray | None = None,
    pattern: Any = None,
    *,
    tool_position: FloatArray | None = None,
    tool_velocity: FloatArray | None = None,
) -> Dynamics:
    """The model as a :class:`Dynamics` with external forces ``f_ext`` held constant.

    ``tool_position`` (B, T, 3), m, and ``tool_velocity`` (B, T, 3), m/s: the tools' tips at ``t = 0``
    and their constant velocity; ``accel(x, v, t)`` evaluates contact with the tips at
    ``tool_position + t * tool_velocity`` (a model with tools needs them). ``pattern``: the model's
    Jacobian block pattern (:func:`~cavity_env.physics.jacobians.block_pattern`) where the caller keeps
    one; else implicit Euler's linearisation builds it per call. A model with contact has no
    linearisation (no contact Jacobian).
    """
    if model.tools is not None and tool_position is None:
        raise ValueError(
            f"the model has {model.n_tools} tool(s): model_dynamics needs tool_position (B, T, 3), m"
        )
    p0 = None if tool_position is None else np.asarray(tool_position, dtype=np.float64)
    tv = None
    if p0 is not None:
        tv = np.zeros_like(p0) if tool_velocity is None else np.asarray(tool_velocity, dtype=np.float64)

    def accel(x: FloatArray, v: FloatArray, t: float) -> FloatArray:
        tips = None if p0 is None or tv is None else p0 + t * tv
        return acceleration(model, x, v, f_ext, tips, tv)

    def linearize(x: FloatArray, v: FloatArray, b: int) -> Any:
        if model.has_contact:
            raise ValueError("implicit_euler: no contact Jacobian; a model with tools or planes needs rk4")
        from cavity_env.physics.jacobians import force_jacobians

        return force_jacobians(model, x[b], v[b], pattern)

    return Dynamics(accel=accel, linearize=linearize, mass=model.mass, inv_mass=model.inv_mass)


def resolve_backend(integrator: str, backend: str) -> str:
    """The backend that will actually run ``integrator`` ("numpy", "numba" or "torch")."""
    if backend not in BACKENDS:
        raise ValueError(f"backend {backend!r} is not one of {list(BACKENDS)}")
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator {integrator!r} is not one of {sorted(INTEGRATORS)}")
    has_kernel = INTEGRATORS[integrator].kernel
    if backend == "numba" and not has_kernel:
        raise ValueError(f"integrator {integrator!r} has no fast kernel; use backend='numpy' or 'auto'")
    if backend == "torch" and not has_kernel:
        raise ValueError(
            f"integrator {integrator!r} has no torch path (the torch backend runs the fixed-step explicit"
            " schemes: explicit_euler, semi_implicit_euler, rk4); use backend='numpy' or 'auto'"
        )
    if backend == "auto":
        return "numba" if has_kernel else "numpy"
    return backend


@dataclass(frozen=True)
class Control:
    """Everything applied to the body from outside during one :meth:`Simulator.advance`."""

    f_ext: FloatArray | None = None
    """External per-vertex forces held over the advance, (B, N, 3) (or broadcastable), N; None = none."""
    tool_position: FloatArray | None = None
    """Tip centre of each tool at the start of the advance, (B, T, 3) (or broadcastable), m. Required
    when the model has tools, refused when it has none."""
    tool_velocity: FloatArray | None = None
    """Velocity of each tool, constant over the advance, (B, T, 3) (or broadcastable), m/s; None = at
    rest. At time ``t`` into the advance the tips are at ``tool_position + t * tool_velocity``."""

    def tool_pose(self, t_s: float) -> FloatArray | None:
        """Tip centres ``tool_position + t_s * tool_velocity`` at ``t_s`` s into the advance, or None."""
        if self.tool_position is None:
            return None
        p0 = np.asarray(self.tool_position, dtype=np.float64)
        return p0 if self.tool_velocity is None else p0 + t_s * np.asarray(self.tool_velocity, np.float64)


NO_CONTROL = Control()
"""Nothing applied from outside."""


class Simulator:
    """A :class:`Model` bound to its step settings: ``advance(state, control)`` and ``inspect(state)``.

    ``integrator`` is a registry name (:data:`~cavity_env.physics.integrators.INTEGRATORS`) with its
    ``options``, or an integrator instance from :func:`make_integrator` (which runs on the NumPy
    backend and keeps its own memory across calls, e.g. the adaptive step size and its statistics). A
    named integrator starts afresh in every :meth:`advance`: control periods are independent calls.
    ``device`` ("cpu", "cuda", "cuda:1", ...; None: the CPU) is where ``backend="torch"`` computes;
    other backends refuse it.
    """

    def __init__(
        self,
        model: Model,
        *,
        dt_s: float,
        substeps: int = 1,
        integrator: str | Integrator = DEFAULT_INTEGRATOR,
        backend: str = "auto",
        options: dict[str, Any] | None = None,
        limits: GuardLimits = DEFAULT_LIMITS,
        device: str | None = None,
    ) -> None:
        if isinstance(substeps, bool) or int(substeps) != substeps or substeps < 1:
            raise ValueError(f"substeps: {substeps!r} must be an int >= 1")
        if not float(dt_s) > 0.0:
            raise ValueError(f"dt: {dt_s!r} must be > 0")
        self.model = model
        self.dt_s = float(dt_s)
        self.substeps = int(substeps)
        self.options = dict(options or {})
        self.limits = limits
        if isinstance(integrator, str):
            self.backend = resolve_backend(integrator, backend)
            make_integrator(integrator, **self.options)  # refuse bad options now, not at the first step
            self.integrator_name = integrator
            self._instance: Integrator | None = None
        else:
            if self.options:
                raise ValueError("options: pass them to make_integrator when giving an integrator instance")
            if backend == "torch":
                raise ValueError(
                    "backend='torch' runs registry integrators by name, not an integrator instance"
                )
            self.backend = "numpy"
            self.integrator_name = getattr(integrator, "name", type(integrator).__name__)
            self._instance = integrator
        if model.terms.bending and self.backend == "numba":
            if backend != "auto":
                raise ValueError(
                    "backend 'numba': the fast kernel has no bending term; use backend 'numpy' (or 'auto',"
                    " which picks it) or 'torch' for a model with [terms] bending"
                )
            self.backend = "numpy"
        if model.has_contact and not INTEGRATORS[self._info_name(integrator)].explicit:
            raise ValueError(
                f"integrator {self.integrator_name!r} has no contact Jacobian: a model with tools or planes"
                " needs an explicit integrator (rk4, semi_implicit_euler, explicit_euler, adaptive_rk)"
            )
        if device is not None and self.backend != "torch":
            raise ValueError(
                f"device: {device!r} is for backend='torch' (this simulator runs {self.backend!r})"
            )
        self.device = device
        self._inspect_backend = "numpy" if backend in ("numpy", "torch") or model.terms.bending else "auto"
        self._prepared: Prepared | None = None
        self._torch_model: Any = None
        self._pattern: Any = None
        # Only implicit Euler linearises; an instance of it is recognised by its class.
        self._linearizes = self.integrator_name in ("implicit_euler", "ImplicitEuler")

    def _info_name(self, integrator: str | Integrator) -> str:
        """The registry name of ``integrator`` (an instance: by its class, e.g. ImplicitEuler)."""
        if isinstance(integrator, str):
            return integrator
        for name, info in INTEGRATORS.items():
            if isinstance(info.factory, type) and isinstance(integrator, info.factory):
                return name
        return DEFAULT_INTEGRATOR  # an unknown instance: taken as explicit (it gets only accel)

    @property
    def prepared(self) -> Prepared:
        """The kernel's arrays for this model (built on first use; kept for the simulator's life)."""
        if self._prepared is None:
            from cavity_env.physics import kernels

            self._prepared = kernels.Prepared(self.model)
        return self._prepared

    @property
    def torch_model(self) -> Any:
        """The model as tensors on ``device`` (:class:`~cavity_env.physics.torch_backend.TorchModel`;
        backend "torch" only, built on first use and kept)."""
        if self.backend != "torch":
            raise ValueError(f"torch_model: this simulator runs backend {self.backend!r}, not 'torch'")
        if self._torch_model is None:
            from cavity_env.physics.torch_backend import TorchModel

            self._torch_model = TorchModel.from_model(self.model, self.device)
        return self._torch_model

    def _advance_torch(
        self, x: FloatArray, v: FloatArray, f: FloatArray | None, tips: Any, tool_v: Any, n: int
    ) -> State:
        tm = self.torch_model  # first: without torch, its import says which extra to install
        import torch

        from cavity_env.physics.torch_backend import advance

        def tensor(a: Any) -> Any:
            return None if a is None else torch.tensor(a, device=tm.device)

        with torch.no_grad():
            xt, vt = advance(
                tm,
                tensor(x),
                tensor(v),
                self.dt_s,
                n,
                self.integrator_name,
                tensor(f),
                tensor(tips),
                tensor(tool_v),
            )
        return State(x=xt.cpu().numpy(), v=vt.cpu().numpy())

    @property
    def jacobian_pattern(self) -> Any:
        """The force Jacobians' block pattern (implicit Euler; built on first use, kept)."""
        if self._pattern is None:
            from cavity_env.physics.jacobians import block_pattern

            self._pattern = block_pattern(self.model)
        return self._pattern

    @property
    def control_dt_s(self) -> float:
        """Simulated time of one :meth:`advance`, ``dt_s * substeps``, s."""
        return self.dt_s * self.substeps

    def advance(self, state: State, control: Control = NO_CONTROL, substeps: int | None = None) -> State:
        """``state`` advanced by ``substeps`` (default: the bound count) steps under ``control``.

        Returns a new :class:`State`; the input is not modified. The tools move as ``control`` says
        over the whole advance: step ``k`` runs from ``t = k dt_s``.
        """
        n = self.substeps if substeps is None else int(substeps)
        if n < 1:
            raise ValueError(f"substeps: {substeps} must be >= 1")
        dtype = self.model.float_dtype
        x = np.array(state.x, dtype=dtype, order="C", copy=True)
        v = np.array(state.v, dtype=dtype, order="C", copy=True)
        f_ext = control.f_ext
        f = None if f_ext is None else np.ascontiguousarray(np.broadcast_to(f_ext, x.shape), dtype=dtype)
        tips, tool_v = tool_motion(self.model, x.shape[0], control.tool_position, control.tool_velocity)
        if self.backend == "numba":
            from cavity_env.physics import kernels

            kernels.advance(
                self.prepared,
                x,
                v,
                f,
                self.dt_s,
                n,
                self.integrator_name,
                tool_position=tips,
                tool_velocity=tool_v,
            )
            return State(x=x, v=v)
        if self.backend == "torch":
            return self._advance_torch(x, v, f, tips, tool_v, n)
        integrate = self._instance or make_integrator(self.integrator_name, **self.options)
        dyn = model_dynamics(
            self.model,
            f,
            self.jacobian_pattern if self._linearizes else None,
            tool_position=tips,
            tool_velocity=tool_v,
        )
        for k in range(n):
            x, v = integrate(dyn.shifted(k * self.dt_s), x, v, self.dt_s)
        return State(x=x, v=v)

    def sense(self, state: State, control: Control = NO_CONTROL, substeps: int | None = None) -> ToolContact:
        """The force sensor on the instruments: contact on each tool at ``state``, with the tools where
        ``control`` puts them at the end of an advance of ``substeps`` (default: the bound count) steps.

        Call it with the state :meth:`advance` returned and the control it ran under. Returns a
        :class:`~cavity_env.physics.contact.ToolContact`: ``tool_force`` (B, T, 3), N, the net contact
        force on each tool (minus what the tool applies to the surface); ``tool_torque`` (B, T, 3),
        N m, about the tip centre; ``penetration`` (B, T), m; ``vertex_force`` (B, N, 3), N, the tools'
        contact on each vertex (planes not included). A model without tools reads T = 0.
        """
        n = self.substeps if substeps is None else int(substeps)
        x = np.ascontiguousarray(state.x, dtype=self.model.float_dtype)
        v = np.ascontiguousarray(state.v, dtype=self.model.float_dtype)
        b = x.shape[0]
        tools = self.model.tools
        if tools is None:
            tool_motion(self.model, b, control.tool_position, control.tool_velocity)  # refuses poses
            out = np.result_type(x.dtype, np.float32)
            return ToolContact(
                np.zeros(x.shape, out),
                np.zeros((b, 0, 3), out),
                np.zeros((b, 0, 3), out),
                np.zeros((b, 0), out),
            )
        p0, tool_v = tool_motion(self.model, b, control.tool_position, control.tool_velocity)
        assert p0 is not None and tool_v is not None
        tips = p0 + (n * self.dt_s) * tool_v
        if self.backend == "numba":
            from cavity_env.physics import kernels

            return kernels.sense(self.prepared, x, v, tips, tool_v)
        if self.backend == "torch":
            tm = self.torch_model
            import torch

            from cavity_env.physics.torch_backend import sense

            with torch.no_grad():
                sensed = sense(tm, *(torch.tensor(a, device=tm.device) for a in (x, v, tips, tool_v)))
            return ToolContact(*(a.cpu().numpy() for a in sensed))
        return tool_contact(self.model.contact_topology, tools, x, v, tips, tool_v)

    def inspect(self, state: State) -> Inspection:
        """The guard's verdict and the diagnostics of ``state`` (one pass, on this backend)."""
        prepared = None if self._inspect_backend == "numpy" else self.prepared
        return inspect_state(
            self.model, state.x, state.v, self.limits, backend=self._inspect_backend, prepared=prepared
        )


def step(
    model: Model,
    state: State,
    f_ext: FloatArray | None = None,
    dt: float = 1e-3,
    *,
    substeps: int = 1,
    integrator: str | Integrator = DEFAULT_INTEGRATOR,
    backend: str = "auto",
    options: dict[str, Any] | None = None,
) -> State:
    """Advance ``state`` by ``substeps`` steps of ``dt`` s under ``f_ext`` (B, N, 3) N, in one call.

    A :class:`Simulator` built for this call only: loops should build one and keep it.
    """
    sim = Simulator(
        model, dt_s=dt, substeps=substeps, integrator=integrator, backend=backend, options=options
    )
    return sim.advance(state, Control(f_ext))
