"""``cavity-env``: every bad input is one line on stderr and exit status 2; outputs stay inside --out."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from cavity_env.cli import main

from .conftest import assert_refused

ROOT = Path(__file__).resolve().parents[1]


def _refused(capsys: pytest.CaptureFixture[str], args: list[str], *parts: str) -> str:
    """Run the command; assert status 2 and a one-line message holding every part (no traceback)."""
    return assert_refused(capsys, main, args, "cavity-env", *parts)


@pytest.mark.parametrize("command", ["press-release", "sweep", "integrators"])
def test_output_path_that_is_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str) -> None:
    """An existing file as --out (or above it) was a FileExistsError traceback."""
    target = tmp_path / "taken"
    target.write_text("not a folder\n")
    _refused(capsys, [command, "--out", str(target)], f"--out '{target}'", "is a file, not a folder")
    _refused(capsys, [command, "--out", str(target / "below")], f"'{target}' is a file, not a folder")


@pytest.mark.parametrize(
    ("dt_ms", "parts"),
    [
        ("0", ("--dt-ms 0: out of range; allowed: > 0 ms ([simulation] dt_s) and <= 100 ms",)),
        ("-1", ("--dt-ms -1: out of range",)),
        ("nan", ("--dt-ms nan: out of range",)),
        ("1000", ("--dt-ms 1000: too large; the limit is 100 ms ([simulation] dt_s)",)),
        ("0.3", ("--dt-ms 0.3: does not divide the press of 2 s",)),
    ],
)
def test_bad_integrator_steps(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], dt_ms: str, parts: tuple[str, ...]
) -> None:
    """A zero step divided by zero; a large one failed deep inside the study."""
    _refused(capsys, ["integrators", "--dt-ms", "0.5", dt_ms, "--out", str(tmp_path)], *parts)
    assert not any(tmp_path.iterdir())  # refused before anything was written


@pytest.mark.parametrize(
    ("args", "parts"),
    [
        (["--forces", "0"], ("--forces 0: out of range; allowed: > 0 N",)),
        (["--forces", "0.1", "-2"], ("--forces -2: out of range",)),
        (["--forces", "1e10"], ("--forces 1e+10: too large; the limit is 1e+09 N",)),
        (["--refine", "-1"], ("--refine -1: out of range; allowed: 0..50",)),
        (["--refine", "many"], ("argument --refine: invalid int value: 'many'", "--help")),
        (["--scenario", "sphere"], ("the press-release experiment needs a [press] table",)),
    ],
)
def test_bad_sweep_arguments(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], parts: tuple[str, ...]
) -> None:
    _refused(capsys, ["sweep", *args, "--out", str(tmp_path / "out")], *parts)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("args", "parts"),
    [
        (["--scenario", "nope"], ("unknown scenario 'nope'; available: ",)),
        (
            ["--set", "press.forse_n=1"],
            (
                "[press]: unknown key(s) forse_n (did you mean force_n?)",
                "(set by the override 'press.forse_n' = 1)",
            ),
        ),
        (["--set", "press.force_n=-1"], ("[press] force_n = -1.0: out of range", "set by the override")),
        (["--set", "press.force_n"], ("--set 'press.force_n': expected KEY=VALUE",)),
        (["--set", "material.ks_shape=0"], ("[material] ks_shape = 0: must be > 0 for this experiment",)),
        (["--backend", "cuda"], ("argument --backend: invalid choice: 'cuda'",)),
    ],
)
def test_bad_press_release_arguments(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], parts: tuple[str, ...]
) -> None:
    _refused(capsys, ["press-release", *args, "--out", str(tmp_path / "out")], *parts)


def test_unknown_integrator_is_refused_before_the_reference_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _refused(capsys, ["integrators", "--integrators", "verlet", "--out", str(tmp_path)], "invalid choice")


def test_a_scene_name_cannot_write_outside_out(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """name = "../x" put the outputs one folder above --out; the schema now refuses such a name."""
    scene = tmp_path / "evil.toml"
    scene.write_text(
        (ROOT / "scenarios" / "press_sphere.toml").read_text().replace('"press_sphere"', '"../x"')
    )
    out = tmp_path / "deep" / "out"
    _refused(
        capsys, ["press-release", "--scenario", str(scene), "--out", str(out)], "name = '../x': not allowed"
    )
    assert not (tmp_path / "deep" / "x_summary.md").exists()


def test_outputs_go_only_under_out(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A short run writes its files in --out and nowhere else (not in the working folder)."""
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    out = tmp_path / "out"
    short = ["--set", "press.press_s=0.05", "--set", "press.duration_s=0.1", "--no-plots"]
    assert main(["press-release", *short, "--out", str(out)]) == 0
    capsys.readouterr()
    assert sorted(p.name for p in out.iterdir()) == [
        "press_sphere_summary.json",
        "press_sphere_summary.md",
        "press_sphere_timeseries.csv",
    ]
    assert not any(work.iterdir())


def test_press_release_on_the_support_plane(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--support``: the same run on a support plane, under its own file names, saying so."""
    short = ["--set", "press.press_s=0.05", "--set", "press.duration_s=0.1", "--no-plots", "--json"]
    assert main(["press-release", *short, "--support", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["support"] is True and "on a support plane under the pinned cap" in out
    assert (tmp_path / "press_sphere_support_summary.json").exists()
    assert main(["press-release", *short, "--out", str(tmp_path)]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["support"] is False


def test_a_genuine_bug_keeps_its_traceback(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Only the project's own error types are turned into status 2; a ValueError from a bug is not."""
    import cavity_env.experiments as experiments

    def broken(*args: object, **kwargs: object) -> None:
        raise ValueError("a bug, not bad input")

    monkeypatch.setattr(experiments, "run_press_release", broken)
    with pytest.raises(ValueError, match="a bug, not bad input"):
        main(["press-release", "--out", str(tmp_path)])


def test_a_real_process_prints_one_line_and_exits_2(tmp_path: Path) -> None:
    """As a shell sees it: status 2, one line on stderr, no traceback."""
    out = subprocess.run(
        [sys.executable, "-m", "cavity_env", "integrators", "--dt-ms", "0", "--out", str(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 2, out.stderr
    assert out.stderr.count("\n") == 1 and "Traceback" not in out.stderr
    assert out.stderr.startswith("cavity-env: error: --dt-ms 0: out of range")


# -- scenes, show, warmup ------------------------------------------------------------------------------
def test_scenes_lists_every_scene_with_its_kind_and_vertex_count(capsys: pytest.CaptureFixture[str]) -> None:
    """One line per scene: name, kind (reach, tool_reach or experiment), vertex count, description."""
    from cavity_env.scene import build_mesh, list_scenarios, load_scene

    assert main(["scenes"]) == 0
    lines = capsys.readouterr().out.splitlines()
    names = list_scenarios()
    assert len(lines) == len(names) and {"sphere", "press_sphere"} <= set(names)
    for name, line in zip(names, lines, strict=True):
        scene = load_scene(name)
        kind = scene.kind
        words = line.split()
        assert words[:4] == [name, kind, str(len(build_mesh(scene).vertices)), "vertices"], line
        assert line.endswith(scene.description)


def test_scenes_names_a_broken_scene_and_lists_the_rest(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A scene file that does not load is one line on stderr; the others are listed; status 2."""
    (tmp_path / "good.toml").write_text((ROOT / "scenarios" / "sphere.toml").read_text())
    (tmp_path / "bad.toml").write_text('name = "bad"\n[material]\nks = -1.0\n')
    monkeypatch.setenv("CAVITY_ENV_SCENARIOS", str(tmp_path))
    assert main(["scenes"]) == 2
    captured = capsys.readouterr()
    assert captured.out.startswith("good ") and captured.out.count("\n") == 1
    assert captured.err.count("\n") == 1 and "bad.toml: [material] ks = -1.0: out of range" in captured.err


@pytest.mark.parametrize(
    ("args", "name"),
    [(["sphere"], "sphere"), (["press_stomach", "--set", "simulation.preset=fast"], "press_stomach")],
)
def test_show_prints_the_built_scene_as_toml_with_units_and_derived_figures(
    capsys: pytest.CaptureFixture[str], args: list[str], name: str
) -> None:
    """The output is TOML that loads back to the built scene (presets resolved); units and docs are
    comments; the derived figures follow."""
    import tomllib

    from cavity_env.scene import build_scene, load_scene, parse_scene, parse_sets
    from cavity_env.scene.spec import Scene

    assert main(["show", *args]) == 0
    text = capsys.readouterr().out
    built = build_scene(load_scene(name, parse_sets(args[2::2], Scene)))
    back = parse_scene(tomllib.loads(text), source=built.scene.source)
    assert back == built.scene
    lines = text.splitlines()
    assert any(line.startswith("ks = 50.0") and "# [N/m] Surface spring stiffness" in line for line in lines)
    assert "[material]" in lines and "[simulation]" in lines and ("[press]" in lines) == (name != "sphere")
    sim = built.scene.simulation
    derived = text.split("# derived\n")[1]
    assert "control period" in derived and f"{sim.control_dt_s:g} s = dt_s {sim.dt_s:g} s" in derived
    assert f"stable-step estimate of {sim.integrator}: {built.stable_dt_s:.4g} s" in derived
    assert f"{built.model.n_vertices} vertices, {built.model.edges.shape[0]} edges" in derived


def test_show_applies_overrides_and_has_a_json_form(capsys: pytest.CaptureFixture[str]) -> None:
    """--set changes the shown value; --json is one object with the scene, units and derived figures."""
    import json

    assert main(["show", "sphere", "--set", "material.ks=80", "--json"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1
    data = json.loads(out)
    assert data["scene"]["material"]["ks"] == 80.0 and data["units"]["material.ks"] == "N/m"
    assert data["derived"]["vertices"] == 162 and data["derived"]["control_period_s"] == pytest.approx(0.02)
    assert main(["show", "sphere", "--set", "material.ks=80"]) == 0
    assert "\nks = 80.0 " in capsys.readouterr().out


@pytest.mark.parametrize(
    ("args", "parts"),
    [
        (["show", "nope"], ("unknown scenario 'nope'; available: ",)),
        (["show", "sphere", "--set", "material.kss=1"], ("unknown key(s) kss (did you mean ks", "override")),
        (["show", "sphere", "--set", "simulation.dt_s=0.05"], ("beyond the stable-step estimate",)),
        (["show"], ("the following arguments are required: scene",)),
        (["scenes", "extra"], ("unrecognized arguments: extra",)),
    ],
)
def test_bad_show_and_scenes_arguments(
    capsys: pytest.CaptureFixture[str], args: list[str], parts: tuple[str, ...]
) -> None:
    _refused(capsys, args, *parts)


def test_warmup_covers_every_kernel_variant() -> None:
    """Both dtypes, each layout the thread count can reach (scalar, threaded scalar, lanes), the
    inspection pass, the probe spread and the renderer."""
    from cavity_env.cli import warmup_variants

    labels = [label for label, _ in warmup_variants()]
    for dtype in ("float64", "float32"):
        ours = [label for label in labels if dtype in label]
        assert any("scalar layout, one env" in label for label in ours)
        assert any("lanes layout" in label for label in ours)
        assert any(label.startswith("inspect") for label in ours)
        assert any(label.startswith("reach step") for label in ours)
        assert all(
            "rk4" in label and "explicit_euler" in label for label in ours if label.startswith("advance")
        )
    assert "probe force spread" in labels and "render frame" in labels


@pytest.mark.slow
def test_warmup_says_so_first_then_loads_the_cache_on_a_second_run() -> None:
    """The notice comes first on stderr, then one progress line per variant; a second run compiles nothing.

    A few seconds once numba's cache is warm (other tests warm most of it); the first run on a fresh
    checkout compiles everything (about 1.5 minutes on 2 busy cores).
    """
    from cavity_env.cli import WARMUP_NOTICE

    runs = [
        subprocess.run(
            [sys.executable, "-m", "cavity_env", "warmup"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=600,
        )
        for _ in range(2)
    ]
    for run in runs:
        assert run.returncode == 0, run.stderr
        err = run.stderr.splitlines()
        assert err[0] == WARMUP_NOTICE
        total = len(err) - 1
        assert total >= 10 and all(line.startswith(f"[{i}/{total}] ") for i, line in enumerate(err[1:], 1))
        assert run.stdout.startswith(f"warmup: {total} kernel variants ready in ")
    assert "(0 functions compiled, " in runs[1].stdout
    assert all(
        line.endswith(("from the cache", "already loaded")) for line in runs[1].stderr.splitlines()[1:]
    )


def test_press_release_on_the_torch_backend_is_the_kernels_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--backend torch`` runs the same experiment: every summary number equals the numba kernel's to
    round-off (float64)."""
    pytest.importorskip("torch")
    short = ["--set", "press.press_s=0.05", "--set", "press.duration_s=0.1", "--no-plots", "--json"]
    runs = {}
    for backend in ("torch", "numba"):
        assert main(["press-release", *short, "--backend", backend, "--out", str(tmp_path / backend)]) == 0
        runs[backend] = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert runs["torch"]["backend"] == "torch" and runs["numba"]["backend"] == "numba"
    for variant, got in runs["torch"]["models"].items():
        want = runs["numba"]["models"][variant]
        for key, value in want.items():
            if isinstance(value, float) and key != "wall_s":
                assert got[key] == pytest.approx(value, rel=1e-9, abs=1e-15), (variant, key)
            elif key != "wall_s":
                assert got[key] == value, (variant, key)


def test_the_torch_backend_without_torch_is_one_line_naming_the_extra(tmp_path: Path) -> None:
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "from cavity_env.cli import main\n"
        "sys.exit(main(['press-release', '--backend', 'torch', '--no-plots', '--out', sys.argv[1]]))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path / "out")], capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and 'pip install "cavity-env[torch]"' in lines[0], out.stderr
