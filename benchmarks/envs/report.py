"""The throughput results: per scenario the rates, ratios and memory; the targets; what bounds them."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from benchmarks.common import fmt_count
from benchmarks.envs.ceiling import CeilingResult
from benchmarks.envs.measure import Row, rate
from benchmarks.envs.runners import SceneInfo

TARGET_RATIO = 5.0
"""Native at B = 64 over SubprocVecEnv (2 processes)."""

TARGET_RATE = 10_000.0
"""env-steps/s, default scenario, native, 2 cores."""

LABELS = (
    ("dummy", "DummyVecEnv"),
    ("native", "native vector env"),
    ("native+sb3", "native + SB3 adapter"),
    ("native-fast", "native, `simulation.preset = fast` (not the default scene)"),
    ("native-f32", "native, `simulation.dtype = float32` (not the default scene)"),
)


def _rate_cells(rows: Sequence[Row], scenario: str, sizes: Sequence[int]) -> list[str]:
    sub2 = rate(rows, scenario, "subproc", 2)
    out = []
    for config, label in LABELS:
        cells = []
        for n in sizes:
            r = rate(rows, scenario, config, n)
            cell = fmt_count(r)
            if config != "dummy" and r is not None:
                dummy = rate(rows, scenario, "dummy", n)
                parts = [f"{r / sub2:.1f}x sub" if sub2 else "", f"{r / dummy:.1f}x dummy" if dummy else ""]
                cell += " (" + ", ".join(p for p in parts if p) + ")"
            cells.append(cell)
        out.append(f"| {label} | " + " | ".join(cells) + " |")
    return out


def _memory_lines(rows: Sequence[Row], scenario: str, sizes: Sequence[int]) -> list[str]:
    out = [
        "Memory per env (KiB): peak over B; *marginal* = (peak at the largest B - peak at the smallest)"
        " / (B difference), the cost of one more env once the one-time construction peak is paid",
        "",
        "| config | " + " | ".join(f"B = {n}" for n in sizes) + " | marginal | method |",
        "|---|" + "---|" * (len(sizes) + 2),
    ]
    for config in ("single", "dummy", "native", "native+sb3", "subproc"):
        got = {r.num_envs: r for r in rows if r.scenario == scenario and r.config == config}
        if not got:
            continue
        method = next(iter(got.values())).mem_method
        if config in ("single", "subproc"):
            first = " ".join(f"{r.mem_per_env_kib:,.0f} (B = {n})" for n, r in got.items())
            cells = [first] + [""] * (len(sizes) - 1)
            marginal = "-"
        else:
            cells = [f"{got[n].mem_per_env_kib:,.0f}" if n in got else "-" for n in sizes]
            lo, hi = min(got), max(got)
            peak = {n: r.mem_per_env_kib * n for n, r in got.items()}
            marginal = f"{(peak[hi] - peak[lo]) / (hi - lo):,.0f}" if hi > lo else "-"
        out.append(f"| {config} | " + " | ".join(cells) + f" | {marginal} | {method} |")
    return out


def tables(
    rows: Sequence[Row], ceilings: Mapping[str, CeilingResult], infos: Mapping[str, SceneInfo]
) -> list[str]:
    """Markdown: per scenario, env-steps/s by config and B, ratios, the ceiling, memory."""
    out: list[str] = []
    sizes = sorted({r.num_envs for r in rows if r.config in ("native", "dummy")})
    for scenario in dict.fromkeys(r.scenario for r in rows):
        info = infos[scenario]
        out += [
            f"### {scenario} ({info.max_steps}-step episodes, {info.substeps} substeps per step,"
            f" {info.settle_steps}-step settle per reset)",
            "",
            "env-steps/s (best round); in brackets: over SubprocVecEnv (2 processes) and over DummyVecEnv at"
            " the same B",
            "",
            "| config | " + " | ".join(f"B = {n}" for n in sizes) + " |",
            "|---|" + "---|" * len(sizes),
            f"| single env | {fmt_count(rate(rows, scenario, 'single', 1))} |" + " |" * (len(sizes) - 1),
        ]
        subs = sorted({r.num_envs for r in rows if r.scenario == scenario and r.config == "subproc"})
        for p in subs:
            cell = f"{fmt_count(rate(rows, scenario, 'subproc', p))} (B = {p})"
            out.append(f"| SubprocVecEnv, {p} processes | {cell} |" + " |" * (len(sizes) - 1))
        out += _rate_cells(rows, scenario, sizes)
        ceiling = ceilings.get(scenario)
        if ceiling:
            b = ceiling.num_envs
            native = rate(rows, scenario, "native", b)
            share = (
                f"; the native env at B = {b} runs at {native / ceiling.env_steps_per_s:.0%} of it"
                if native
                else ""
            )
            out += [
                "",
                f"Physics ceiling (simulators alone, B = {b}): {ceiling.env_substeps_per_s:,.0f}"
                f" env-substeps/s for control steps and {ceiling.settle_substeps_per_s:,.0f} for goal"
                f" settling = {ceiling.env_steps_per_s:,.0f} env-steps/s with {info.substeps} substeps per"
                f" step and the reset's {info.settle_steps} settle steps spread over {info.max_steps}"
                f" steps{share}.",
            ]
        out += ["", *_memory_lines(rows, scenario, sizes), ""]
    return out


def targets(rows: Sequence[Row], default_scenario: str) -> list[str]:
    """The two targets with measured values and verdicts."""
    lines = ["## Targets", "", "| target | measured | verdict |", "|---|---|---|"]
    for scenario in dict.fromkeys(r.scenario for r in rows):
        native, sub = rate(rows, scenario, "native", 64), rate(rows, scenario, "subproc", 2)
        if native and sub:
            ratio = native / sub
            verdict = "met" if ratio >= TARGET_RATIO else f"missed by {TARGET_RATIO / ratio:.2f}x"
            lines.append(
                f"| {scenario}: native B = 64 >= {TARGET_RATIO:g}x SubprocVecEnv (2 processes) |"
                f" {native:,.0f} / {sub:,.0f} = {ratio:.1f}x | {verdict} |"
            )
    best = max(
        (r.best_env_steps_per_s for r in rows if r.scenario == default_scenario and r.config == "native"),
        default=None,
    )
    if best is not None:
        verdict = "met" if best >= TARGET_RATE else f"missed by {TARGET_RATE / best:.2f}x"
        target = f"{default_scenario}: native >= {TARGET_RATE:,.0f} env-steps/s (best B)"
        lines.append(f"| {target} | {best:,.0f} | {verdict} |")
    return lines


def why(
    rows: Sequence[Row],
    ceilings: Mapping[str, CeilingResult],
    profile: Mapping[str, float],
    infos: Mapping[str, SceneInfo],
    profile_n: int,
) -> list[str]:
    """What bounds the native env: the physics ceiling, the profile, the reset's share."""
    scenario = next(iter(ceilings))
    info, c = infos[scenario], ceilings[scenario]
    b = c.num_envs
    native = rate(rows, scenario, "native", b)
    out = [
        "",
        "## Why",
        "",
        f"* The native env is bound by the physics. On {scenario} one env-step is {info.substeps}"
        f" {info.integrator} substeps in {info.dtype}, and each reset settles the new goal for"
        f" {info.settle_steps} substeps ({info.settle_steps / info.max_steps:g} per step over a"
        f" {info.max_steps}-step episode) in {info.settle_dtype} (`[goal] settle_dtype`), which the"
        f" simulator runs {c.settle_substeps_per_s / c.env_substeps_per_s:.1f}x as fast: settling is"
        f" {c.settle_share:.0%} of the physics. The simulators alone allow {c.env_steps_per_s:,.0f}"
        f" env-steps/s at B = {b} in this run",
    ]
    if native:
        out[-1] += f", and the native env reaches {native / c.env_steps_per_s:.0%} of that."
        if info.contact and native > c.env_steps_per_s:
            out[-1] += (
                " It can pass it: the ceiling holds the tools pressed to their goal configurations in"
                " every stage, while random actions leave them clear of the surface much of the time, so"
                " for a tool scene the ceiling is a pessimistic bound."
            )
    if profile:
        parts = ", ".join(f"{name} {share:.0%}" for name, share in profile.items())
        out.append(
            f"* Profile of one native episode at B = {profile_n} on {scenario} (cProfile through the public"
            f" `step`; own time by package layer, a builtin's charged to its callers): {parts}."
        )
    sub = rate(rows, scenario, "subproc", 2)
    if native and sub:
        head = (
            f"* Against SubprocVecEnv (2 processes, {sub:,.0f} env-steps/s): both use the two cores. The"
            " native env makes one kernel call per control step for all envs"
        )
        contact = (
            "; contact, which walks features by index and has nothing to vectorise, runs lane by lane"
            " inside it"
            if info.contact
            else ""
        )
        out.append(
            head + f", in the across-env SIMD layout (from 32 envs: 2 threads x 16 lanes{contact}), and"
            " one compiled pass for the guard and diagnostics; each SubprocVecEnv worker steps one env in"
            " the scalar layout and adds per-env Python, pickling and IPC. At B = 16 the native env runs"
            " the scalar layout too (8 envs per thread), so its gain there is the per-env overhead alone."
        )
    for name, ceiling in ceilings.items():
        sub_n = rate(rows, name, "subproc", 2)
        if not sub_n:
            continue
        bound = ceiling.env_steps_per_s / sub_n
        verdict = (
            "room for the 5x target"
            if bound >= TARGET_RATIO
            else f"so no env-side change reaches {TARGET_RATIO:g}x there; only cheaper physics can"
        )
        line = (
            f"* The ceiling against the ratio target: on {name} the simulators alone allow"
            f" {ceiling.env_steps_per_s:,.0f} env-steps/s at B = {ceiling.num_envs}, {bound:.1f}x"
            f" SubprocVecEnv, {verdict}."
        )
        f32 = rate(rows, name, "native-f32", ceiling.num_envs)
        if f32:
            line += (
                f" The same scene in float32 (`simulation.dtype`) runs {f32:,.0f} at B = {ceiling.num_envs}"
                f" ({f32 / sub_n:.1f}x SubprocVecEnv)."
            )
        out.append(line)
    fast = [r for r in rows if r.scenario == scenario and r.config == "native-fast"]
    if fast and native:
        top = max(fast, key=lambda r: r.best_env_steps_per_s)
        out.append(
            f"* The `fast` preset (semi-implicit Euler near its stable step; not the default scene) reached"
            f" {top.best_env_steps_per_s:,.0f} env-steps/s (B = {top.num_envs}),"
            f" {top.best_env_steps_per_s / native:.1f}x the default at B = {b}: its step is cheaper, but it"
            " also takes more, shorter steps per control period and per goal settling."
        )
    return out
