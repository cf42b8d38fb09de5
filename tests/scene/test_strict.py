"""The strict loader: each type, range and key error names file, table, key, value, allowed; --set pairs."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any, get_type_hints

import numpy as np
import pytest

from cavity_env.physics.model import Terms
from cavity_env.scene import (
    EpisodeSpec,
    GoalSpec,
    MaterialSpec,
    MeshSpec,
    PressSpec,
    ProbeSpec,
    RewardSpec,
    Scene,
    SceneError,
    SimulationSpec,
    SupportSpec,
)
from cavity_env.scene.strict import (
    StrictError,
    apply_overrides,
    convert,
    describe_range,
    field_docs,
    from_dict,
    key_hint,
    parse_set_value,
    parse_sets,
    spec,
    validate_fields,
)

SPECS: tuple[type, ...] = (
    MeshSpec,
    MaterialSpec,
    SupportSpec,
    SimulationSpec,
    ProbeSpec,
    GoalSpec,
    RewardSpec,
    EpisodeSpec,
    PressSpec,
)
"""Every table class with spec metadata (Terms comes from physics and has no ranges)."""


def test_string_for_number_names_the_range(refused: Callable[..., str]) -> None:
    """PyYAML's classic: '1e6' in quotes is a string in TOML too, and is refused with the range."""
    refused(
        """
        [material]
        ks = "1e6"
        """,
        "[material] ks = '1e6'",
        "must be a number",
        "allowed: >= 0 and <= 1e+09",
    )


def test_unknown_top_level_key_lists_allowed_keys_but_not_source(refused: Callable[..., str]) -> None:
    """The loader-set `source` is not advertised as a key the file may set."""
    message = refused('nmae = "typo"\n', "top level", "unknown key(s) nmae", "allowed keys: name, descr")
    assert "source" not in message.split("allowed keys:")[1]


def test_unknown_key_in_a_table(refused: Callable[..., str]) -> None:
    """A typo inside a table names the table and lists its keys."""
    refused(
        "[material]\nkss = 1.0\n",
        "[material]",
        "unknown key(s) kss",
        "allowed keys: total_mass_kg, ks, kd, ks_shape, kd_shape, gamma",
    )


def test_unknown_key_in_the_physics_terms_table(refused: Callable[..., str]) -> None:
    """[terms] maps onto physics' Terms, strictly too."""
    refused(
        "[terms]\nfriction = true\n", "[terms]", "unknown key(s) friction", "allowed keys: surface_springs"
    )


@pytest.mark.parametrize(
    ("text", "parts"),
    [
        ("[material]\nks = true\n", ("[material] ks = True", "must be a number", "allowed: >= 0")),
        ('[material]\nks = "50"\n', ("[material] ks = '50'", "must be a number")),
        ("[material]\nks = 1979-05-27\n", ("[material] ks = datetime.date(1979, 5, 27)", "must be a number")),
        ("[simulation]\nsubsteps = 2.5\n", ("[simulation] substeps = 2.5", "integer", ">= 1 and <= 100000")),
        ("[simulation]\nsubsteps = 2.0\n", ("[simulation] substeps = 2.0", "must be an integer")),
        ("[terms]\ngravity = 1\n", ("[terms] gravity = 1", "must be true or false")),
        ('[simulation]\nallow_unstable_dt = "yes"\n', ("allow_unstable_dt = 'yes'", "true or false")),
        ("[support]\ndirection = 1.0\n", ("[support] direction = 1.0", "must be an array of 3 elements")),
        ('[support]\ndirection = "up"\n', ("[support] direction = 'up'", "must be an array of 3 elements")),
        ("[support]\ndirection = [0.0, 1.0]\n", ("direction = [0.0, 1.0]", "must have exactly 3 elements")),
        ("[support]\ndirection = [0, 0, 1, 0]\n", ("direction = [0, 0, 1, 0]", "exactly 3 elements")),
        ('[support]\ndirection = [0.0, "z", 1.0]\n', ("[support] direction[1] = 'z'", "must be a number")),
        (
            "[support]\nindices = [1.5]\n",
            ("[support] indices[0] = 1.5", "must be an integer", "allowed: >= 0"),
        ),
        ("[support]\nindices = 3\n", ("[support] indices = 3", "must be an array")),
        ("[goal]\nforce_fraction_range = 0.5\n", ("force_fraction_range = 0.5", "array of 2 elements")),
        ("[probes]\ndirections = [1.0, 0.0, 0.0]\n", ("[probes] directions[0] = 1.0", "array of 3")),
        ("name = 3\n", ("name = 3", "must be a string")),
        ("[mesh]\nparams = 3\n", ("[mesh] params = 3", "must be a table")),
        ("mesh = 3\n", ("[mesh] must be a table, got 3",)),
        ("press = [1.0]\n", ("[press] must be a table, got [1.0]",)),
        ("[simulation]\nintegrator = 4\n", ("[simulation] integrator = 4", "allowed: 'explicit_euler'")),
    ],
)
def test_wrong_type_is_refused(refused: Callable[..., str], text: str, parts: tuple[str, ...]) -> None:
    """Strings for numbers, bools for numbers, numbers for bools, scalars for vectors, wrong lengths."""
    refused(text, *parts)


@pytest.mark.parametrize(
    ("text", "parts"),
    [
        ("[material]\nks = -1.0\n", ("[material] ks = -1.0", "out of range", "allowed: >= 0 and <= 1e+09")),
        ("[material]\ntotal_mass_kg = 0.0\n", ("total_mass_kg = 0.0", "allowed: > 0 and <= 10000")),
        ("[material]\ntotal_mass_kg = 0\n", ("[material] total_mass_kg = 0.0", "> 0")),
        ("[simulation]\ndt_s = 0.5\n", ("[simulation] dt_s = 0.5", "allowed: > 0 and <= 0.1")),
        ("[simulation]\ndt_s = -1e-3\n", ("[simulation] dt_s = -0.001", "allowed: > 0 and <= 0.1")),
        ("[simulation]\nsubsteps = 0\n", ("[simulation] substeps = 0", "allowed: >= 1 and <= 100000")),
        ("[support]\nfraction = 1.0\n", ("[support] fraction = 1.0", "allowed: > 0 and < 1")),
        ("[support]\nindices = [3, -1]\n", ("[support] indices[1] = -1", "allowed: >= 0")),
        ("[goal]\nforce_fraction_range = [0.2, 1.5]\n", ("force_fraction_range[1] = 1.5", ">= 0 and <= 1")),
        ("[probes]\ncount = 33\n", ("[probes] count = 33", "allowed: >= 1 and <= 32")),
        ("[press]\nforce_n = -0.1\n", ("[press] force_n = -0.1", "allowed: >= 0")),
    ],
)
def test_out_of_range_is_refused(refused: Callable[..., str], text: str, parts: tuple[str, ...]) -> None:
    """Negative stiffness, zero mass, too large a step, zero substeps, ..."""
    refused(text, *parts)


@pytest.mark.parametrize(
    ("table", "key", "bad", "allowed"),
    [
        ("simulation", "integrator", "verlet", "'explicit_euler', 'semi_implicit_euler', 'rk4'"),
        ("simulation", "backend", "cuda", "'auto', 'numpy', 'numba'"),
        ("simulation", "dtype", "float16", "'float64', 'float32'"),
        ("support", "pin", "all", "'none', 'cap', 'both_ends', 'indices'"),
        ("probes", "mode", "pull", "'push', 'grasp'"),
        ("probes", "placement", "random", "'fixed', 'sampled'"),
        ("mesh", "primitive", "torus", "'icosphere', 'ellipsoid', 'capsule', 'tube', 'stomach'"),
        ("simulation", "integrator", "RK4", "'rk4'"),
    ],
)
def test_literal_choice_violation_lists_the_choices(
    refused: Callable[..., str], table: str, key: str, bad: str, allowed: str
) -> None:
    """A name outside a Literal is refused with every choice (case matters)."""
    refused(f'[{table}]\n{key} = "{bad}"\n', f"[{table}] {key} = '{bad}'", "not an allowed choice", allowed)


@pytest.mark.parametrize(
    ("text", "shown"),
    [
        ("[material]\nks = nan\n", "[material] ks = nan"),
        ("[material]\nks = inf\n", "[material] ks = inf"),
        ("[material]\ngamma = -inf\n", "[material] gamma = -inf"),
        ("[probes]\npatch_radius_m = +inf\n", "[probes] patch_radius_m = inf"),
        ("[support]\ndirection = [nan, 0.0, 1.0]\n", "[support] direction[0] = nan"),
        ("[simulation]\ngravity_m_s2 = [0.0, 0.0, -inf]\n", "[simulation] gravity_m_s2[2] = -inf"),
    ],
)
def test_non_finite_is_refused(refused: Callable[..., str], text: str, shown: str) -> None:
    """TOML's nan and inf parse as floats; the schema refuses them, in scalars and in vectors."""
    refused(text, shown, "must be a finite number")


def test_nan_names_the_range(refused: Callable[..., str]) -> None:
    """TOML's `nan` is a float: refused as non-finite, with the range."""
    refused("[material]\nks = nan\n", "[material] ks = nan", "finite", "allowed: >= 0 and <= 1e+09")


def _bounded_fields() -> list[tuple[type, str, str, float]]:
    """(class, field, bound kind, bound) for every scalar numeric field with a range."""
    out = []
    for cls in SPECS:
        hints = get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if hints[f.name] in (int, float):
                out += [
                    (cls, f.name, k, f.metadata[k])
                    for k in ("gt", "ge", "lt", "le")
                    if f.metadata.get(k) is not None
                ]
    return out


@pytest.mark.parametrize(
    ("cls", "name", "kind", "bound"),
    _bounded_fields(),
    ids=lambda v: v.__name__ if isinstance(v, type) else str(v),
)
def test_every_range_bound_is_enforced_exactly(cls: type, name: str, kind: str, bound: float) -> None:
    """Inclusive bounds accept the bound, exclusive ones refuse it; one step past is always refused."""
    is_int = get_type_hints(cls)[name] is int
    outward = -1.0 if kind in ("gt", "ge") else 1.0
    past = bound + outward if is_int else math.nextafter(bound, outward * math.inf)
    at = int(bound) if is_int else float(bound)

    def load(value: float) -> Any:
        return from_dict(cls, {name: value}, source="<test>", table="t", error=SceneError)

    with pytest.raises(SceneError, match=rf"\[t\] {name} = .*out of range; allowed: "):
        load(int(past) if is_int else past)
    if kind in ("ge", "le"):
        assert getattr(load(at), name) == at
    else:
        with pytest.raises(SceneError, match="out of range"):
            load(at)


@pytest.mark.parametrize("cls", (*SPECS, Terms, Scene), ids=lambda c: c.__name__)
def test_defaults_satisfy_their_own_ranges(cls: type) -> None:
    """Writing the defaults out as TOML values and reading them back gives the defaults."""

    def as_toml(value: Any) -> Any:
        if isinstance(value, tuple):
            return [as_toml(v) for v in value]
        if isinstance(value, dict):
            return {k: as_toml(v) for k, v in value.items() if v is not None}
        return value

    raw = {k: v for k, v in as_toml(dataclasses.asdict(cls())).items() if k != "source" and v is not None}
    assert from_dict(cls, raw, source="<defaults>") == cls()


@pytest.mark.parametrize("cls", (*SPECS, Terms, Scene), ids=lambda c: c.__name__)
def test_spec_dataclasses_are_frozen(cls: type) -> None:
    """Assigning to any field of a loaded table raises."""
    obj = cls()
    for f in dataclasses.fields(cls):
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(obj, f.name, getattr(obj, f.name))


@pytest.mark.parametrize("cls", (*SPECS, Terms, Scene), ids=lambda c: c.__name__)
def test_field_docs_document_every_value_field(cls: type) -> None:
    """Every key has a meaning, bools say so, and every scalar number declares its range."""
    for doc in field_docs(cls):
        assert doc.doc, f"{cls.__name__}.{doc.key} has no doc"
        if doc.type == "bool":
            assert doc.allowed == "true or false"
        if doc.type in ("float", "int"):
            assert doc.allowed != "any", f"{cls.__name__}.{doc.key}: give it a range in spec(...)"


def test_field_docs_list_literal_choices_and_defaults() -> None:
    """The Literal-typed keys show their choices (they showed 'any'); dict defaults show {} (not None)."""
    sim = {d.key: d for d in field_docs(SimulationSpec)}
    assert sim["integrator"].allowed.startswith("one of 'explicit_euler', 'semi_implicit_euler', 'rk4'")
    assert sim["dtype"].allowed == "one of 'float64', 'float32'"
    assert sim["backend"].allowed == "one of 'auto', 'numpy', 'numba', 'torch'"
    assert sim["options"].default == {} and sim["options"].type == "table"
    assert sim["dt_s"].allowed == "> 0 and <= 0.1" and sim["dt_s"].unit == "s"
    assert sim["gravity_m_s2"].type == "[float, float, float]"
    support = {d.key: d for d in field_docs(SupportSpec)}
    assert support["pin"].allowed == "one of 'none', 'cap', 'both_ends', 'indices'"
    assert support["indices"].allowed == "each >= 0" and support["indices"].type == "[int, ...]"
    assert {d.key: d for d in field_docs(ProbeSpec)}["directions"].type == "[[float, float, float], ...]"


def test_field_docs_skip_tables_and_the_loader_set_source() -> None:
    """Scene's own rows are its top-level values: sub-tables (press too) and `source` are not keys."""
    assert [d.key for d in field_docs(Scene)] == ["name", "description", "kind"]


def test_field_docs_read_attribute_docstrings_of_physics_terms() -> None:
    """Terms documents its fields with attribute docstrings, not spec metadata."""
    docs = {d.key: d.doc for d in field_docs(Terms)}
    assert set(docs) == {f.name for f in dataclasses.fields(Terms)}
    assert "eq. 2" in docs["surface_springs"]


def test_describe_range() -> None:
    """Ranges in words, as the errors and the docs show them."""
    assert describe_range({"gt": 0.0, "le": 1e6}) == "> 0 and <= 1e+06"
    assert describe_range({"ge": 1, "lt": 10}) == ">= 1 and < 10"
    assert describe_range({"choices": ("a", "b")}) == "one of 'a', 'b'"
    assert describe_range({}) == "any"


def test_apply_overrides_sets_dotted_keys_without_touching_the_input() -> None:
    """Dotted keys reach into nested tables, create missing ones, and leave the original alone."""
    raw = {"material": {"ks": 50.0}, "mesh": {"params": {"radius_m": 0.05}}}
    out = apply_overrides(
        raw,
        {"material.ks": 80.0, "mesh.params.radius_m": 0.04, "press.force_n": 0.2, "name": "x"},
        source="s",
    )
    assert out == {
        "material": {"ks": 80.0},
        "mesh": {"params": {"radius_m": 0.04}},
        "press": {"force_n": 0.2},
        "name": "x",
    }
    assert raw == {"material": {"ks": 50.0}, "mesh": {"params": {"radius_m": 0.05}}}


@pytest.mark.parametrize("dotted", ["material..ks", ".ks", "material.", ""])
def test_apply_overrides_refuses_malformed_keys(dotted: str) -> None:
    """An empty part is a typo, never a key."""
    with pytest.raises(StrictError, match=r"src: override .*not a dotted key like 'material.ks'"):
        apply_overrides({}, {dotted: 1.0}, source="src")


def test_apply_overrides_refuses_to_descend_into_a_value() -> None:
    """'material.ks.x' would turn a number into a table."""
    with pytest.raises(StrictError, match=r"src: override 'material.ks.x': 'ks' is a value, not a table"):
        apply_overrides({"material": {"ks": 50.0}}, {"material.ks.x": 1.0}, source="src")


def test_describe_range_writes_every_digit_of_an_inexact_bound() -> None:
    """``:g`` would print 2147483647 as 2.14748e+09, a bound the value may not reach."""
    assert describe_range({"ge": 0, "le": 2**31 - 1}) == ">= 0 and <= 2147483647"
    assert describe_range({"le": 1_000_000}) == "<= 1e+06"
    assert describe_range({"pattern": "[a-z]+"}) == "text matching [a-z]+"


@pytest.mark.parametrize(
    ("value", "hint", "expected"),
    [
        (np.float32(80), float, 80.0),
        (np.float64(0.5), float, 0.5),
        (np.int64(3), float, 3.0),
        (np.int64(3), int, 3),
        (np.uint8(7), int, 7),
        (np.bool_(True), bool, True),
        (np.str_("rk4"), str, "rk4"),
        (np.array([0.0, 0.0, 1.0]), tuple[float, float, float], (0.0, 0.0, 1.0)),
        (np.array([1, 2]), tuple[int, ...], (1, 2)),
    ],
)
def test_numpy_scalars_and_arrays_are_accepted(value: Any, hint: Any, expected: Any) -> None:
    """A NumPy scalar is the number it holds (it was refused as "must be a number"); stored as Python's."""
    got = convert(value, hint, {"ge": 0}, "<t>: x")
    assert got == expected and type(got) is type(expected)
    if isinstance(got, tuple):
        assert all(type(g) is type(e) for g, e in zip(got, expected, strict=True))


@pytest.mark.parametrize(
    ("value", "hint", "message"),
    [
        (np.bool_(True), float, "must be a number"),
        (np.bool_(False), int, "must be an integer"),
        (True, float, "must be a number"),
        (np.float64(2.5), int, "must be an integer"),
        (np.float32("nan"), float, "must be a finite number"),
        (np.int64(-1), int, "out of range; allowed: >= 0"),
        (np.float64(1.0), bool, "must be true or false"),
    ],
)
def test_numpy_bools_are_not_numbers(value: Any, hint: Any, message: str) -> None:
    """Bools stay refused as numbers, whichever library made them; ranges apply to NumPy values too."""
    with pytest.raises(StrictError, match=message):
        convert(value, hint, {"ge": 0}, "<t>: x")


def test_numpy_scalar_overrides_reach_the_scene() -> None:
    """np.float32(80) for ks and np.int64(3) for substeps, as a sweep script would pass them."""
    from cavity_env.scene import load_scene

    scene = load_scene("sphere", {"material.ks": np.float32(80), "simulation.substeps": np.int64(3)})
    assert scene.material.ks == 80.0 and type(scene.material.ks) is float
    assert scene.simulation.substeps == 3 and type(scene.simulation.substeps) is int


def test_a_huge_integer_is_out_of_range_not_an_overflow() -> None:
    """math.isfinite(10**400) raises OverflowError; a Python int is finite and compared exactly."""
    with pytest.raises(
        StrictError, match=r"\[simulation\] substeps = 1000.*out of range; allowed: >= 1 and <= 100000"
    ):
        from_dict(SimulationSpec, {"substeps": 10**400}, source="<t>", table="simulation")


def test_unknown_key_suggests_the_close_one(refused: Callable[..., str]) -> None:
    refused("[material]\nkss = 1.0\n", "unknown key(s) kss (did you mean ks?)")


def test_a_text_pattern_is_enforced() -> None:
    @dataclasses.dataclass(frozen=True)
    class Named:
        name: str = spec("a", doc="A name.", pattern="[a-z]+")

    assert from_dict(Named, {"name": "abc"}, source="<t>").name == "abc"
    with pytest.raises(
        StrictError, match=r"<t>: name = 'a/b': not allowed; allowed: text matching \[a-z\]\+"
    ):
        from_dict(Named, {"name": "a/b"}, source="<t>")


def test_validate_fields_checks_and_normalises_an_instance() -> None:
    """For __post_init__: a config built in code is refused like a file, and stored as its field types."""

    @dataclasses.dataclass(frozen=True)
    class Config:
        rate: float = spec(0.5, doc="A rate.", ge=0.0, le=1.0)
        widths: tuple[int, ...] = spec((8,), doc="Widths.", ge=1)

        def __post_init__(self) -> None:
            validate_fields(self, source="Config")

    config = Config(rate=1, widths=[4, 2])  # type: ignore[arg-type]
    assert config.rate == 1.0 and type(config.rate) is float and config.widths == (4, 2)
    with pytest.raises(StrictError, match=r"^Config: rate = 2.0: out of range; allowed: >= 0 and <= 1$"):
        Config(rate=2.0)
    with pytest.raises(StrictError, match=r"Config: widths\[1\] = 0: out of range"):
        Config(widths=(4, 0))


def test_errors_carry_the_dotted_keys_at_fault() -> None:
    """So the scene loader blames an override only when it set the key (no guessing from the words)."""
    with pytest.raises(StrictError) as info:
        from_dict(Scene, {"material": {"ks": -1.0}}, source="<t>")
    assert info.value.keys == ("material.ks",)
    with pytest.raises(StrictError) as info:
        from_dict(Scene, {"material": {"kss": 1.0, "kdd": 2.0}}, source="<t>")
    assert info.value.keys == ("material.kdd", "material.kss")


def test_key_hint_walks_dotted_keys() -> None:
    assert key_hint(Scene, "material.ks") is float
    assert key_hint(Scene, "name") is str
    assert key_hint(Scene, "mesh.params.radius_m") is None  # a free-form table
    assert key_hint(Scene, "nothing.here") is None


@pytest.mark.parametrize(
    ("text", "hint", "value"),
    [
        ("1e-3", float, 1e-3),
        ("true", bool, True),
        ("[0, 0, 1]", None, [0, 0, 1]),
        ("rk4", None, "rk4"),  # not a TOML value: the bare word, for the loader to judge by key
        ('"rk4"', str, "rk4"),
        ("1.0", str, "1.0"),  # a text field takes the text as it is
        ("a/b", str, "a/b"),
        ("[1, 2", None, "[1, 2"),
    ],
)
def test_parse_set_value(text: str, hint: Any, value: Any) -> None:
    assert parse_set_value(text, hint) == value


def test_parse_sets_is_typed_by_the_target_and_refuses_malformed_pairs() -> None:
    sets = parse_sets(
        ["material.ks=80", "name = 123", " simulation.integrator=rk4", "press.force_n=1e-1"], Scene
    )
    assert sets == {"material.ks": 80, "name": "123", "simulation.integrator": "rk4", "press.force_n": 0.1}
    for bad in ("material.ks", "=3", ""):
        with pytest.raises(StrictError, match=r"^--set .*: expected KEY=VALUE"):
            parse_sets([bad], Scene)


def test_the_old_schema_module_still_re_exports() -> None:
    """Code that imports the loader under its old name keeps working, raising SceneError as before."""
    from cavity_env.scene import schema

    assert schema.spec is spec and schema.field_docs is field_docs
    with pytest.raises(SceneError, match=r"\[material\] ks = -1.0"):
        schema.from_dict(Scene, {"material": {"ks": -1.0}}, source="<t>")
    with pytest.raises(SceneError, match="is a value, not a table"):
        schema.apply_overrides({"a": 1}, {"a.b": 2}, source="<t>")
