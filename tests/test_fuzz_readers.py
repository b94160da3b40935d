"""Fuzzing the readers of user files (issue 9): the RVE HDF5 reader, the LAMMPS data
reader, the scene TOML reader, the grain-size CSV reader and the gmsh mesh reader
(issue 11).  Whatever the input, each gives a valid object or the project's own
InputError, never another exception.

Bounded example counts (``deadline=None``: the first call pays for imports) keep
the module to seconds; the LAMMPS data reader starts LAMMPS per example and is
marked ``lammps``.  ``TWOSCALE_FUZZ_EXAMPLES=2000`` searches harder.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from coupler.errors import InputError
from coupler.rve import RVE, example_rve_path, load_rve

EXAMPLES = int(os.environ.get("TWOSCALE_FUZZ_EXAMPLES", "60"))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

ODD_FLOATS = st.sampled_from([0.0, -0.0, 1.0, -1.0, 1e-300, 1e300, math.inf, -math.inf, math.nan])
NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    ODD_FLOATS,
    st.integers(min_value=-(2**70), max_value=2**70),
)


def _expect_valid_or_input_error(read, *args):
    """``read(*args)``: an object, or InputError; anything else fails the test."""
    try:
        return read(*args)
    except InputError as exc:
        assert "\n" not in str(exc), str(exc)  # one readable line
        return None


# ------------------------------------------------------------------ RVE HDF5


def _array(draw, kind: str):
    shape = tuple(draw(st.lists(st.integers(0, 4), min_size=0, max_size=3)))
    size = int(np.prod(shape)) if shape else 1
    if kind == "float":
        values = draw(st.lists(NUMBERS.map(float), min_size=size, max_size=size))
        return np.array(values, dtype=float).reshape(shape)
    if kind == "int":
        values = draw(st.lists(st.integers(-(2**31), 2**31), min_size=size, max_size=size))
        return np.array(values, dtype=np.int64).reshape(shape)
    if kind == "bool":
        return np.array(draw(st.lists(st.booleans(), min_size=size, max_size=size))).reshape(shape)
    if kind == "complex":
        return (np.ones(size) * (1 + 2j)).reshape(shape)
    if kind == "string":
        return np.array([draw(st.text(max_size=5)).encode() for _ in range(size)]).reshape(shape)
    raise AssertionError(kind)


KINDS = ("float", "float", "float", "int", "bool", "complex", "string")


@st.composite
def rve_files(draw):
    """A dict describing an HDF5 file: each field absent, a group, or an odd dataset."""
    base = load_rve(example_rve_path())
    fields = {}
    for name, good in (("positions", base.positions), ("radii", base.radii), ("cell", base.cell)):
        how = draw(st.sampled_from(["good", "good", "absent", "group", "odd", "scaled"]))
        if how == "good":
            fields[name] = good
        elif how == "scaled":
            with np.errstate(all="ignore"):
                fields[name] = good * draw(NUMBERS.map(float))
        elif how == "odd":
            fields[name] = _array(draw, draw(st.sampled_from(KINDS)))
        elif how == "group":
            fields[name] = "group"
    attrs = {}
    for name, good in (("kn", base.kn), ("dimension", 2)):
        how = draw(st.sampled_from(["good", "good", "absent", "number", "text", "array"]))
        if how == "good":
            attrs[name] = good
        elif how == "number":
            attrs[name] = draw(NUMBERS)
        elif how == "text":
            attrs[name] = draw(st.text(max_size=6))
        elif how == "array":
            attrs[name] = _array(draw, draw(st.sampled_from(("float", "int"))))
    extra = draw(
        st.dictionaries(
            # HDF5 names end at a NUL: "\x00" is no name a file can hold
            st.text(st.characters(exclude_characters="\x00"), min_size=1, max_size=5),
            st.one_of(NUMBERS, st.text(max_size=5)),
            max_size=3,
        )
    )
    return fields, attrs, extra


def _write_h5(path, fields, attrs, extra):
    with h5py.File(path, "w") as f:
        for name, value in fields.items():
            if isinstance(value, str):
                f.create_group(name)
            else:
                f.create_dataset(name, data=value)
        for name, value in {**extra, **attrs}.items():
            try:
                f.attrs[name] = value
            except (TypeError, ValueError, OverflowError, RuntimeError):
                pass  # h5py cannot store it: not a file a user can have


@pytest.mark.filterwarnings("error")  # e.g. complex positions silently made real
@FUZZ
@given(spec=rve_files())
def test_rve_hdf5_reader_gives_an_rve_or_an_input_error(tmp_path, spec):
    path = tmp_path / "fuzz.h5"
    _write_h5(path, *spec)
    rve = _expect_valid_or_input_error(load_rve, path)
    if rve is not None:
        assert isinstance(rve, RVE) and rve.positions.shape == (rve.n_particles, rve.dimension)
        assert np.all(np.isfinite(rve.positions)) and np.all(rve.radii > 0) and rve.kn > 0


@FUZZ
@given(data=st.binary(max_size=600), keep=st.integers(0, 4000))
def test_rve_reader_on_truncated_or_random_bytes(tmp_path, data, keep):
    good = example_rve_path().read_bytes()
    for name, content in (("random.h5", data), ("cut.h5", good[:keep] + data[:16])):
        path = tmp_path / name
        path.write_bytes(content)
        _expect_valid_or_input_error(load_rve, path)


def test_a_corrupt_rve_file_is_an_input_error_naming_the_file(tmp_path):
    """Byte flips inside the example RVE's HDF5 file: each is read or refused in one line
    naming the file.  Failed before the fix: h5py's OSError ("bad global heap collection
    signature", at the global heap of the string attributes) reached the CLI naming no file,
    and its RuntimeError and KeyError were tracebacks."""
    good = bytearray(example_rve_path().read_bytes())
    offsets = [good.find(b"GCOL")] + list(range(0, len(good), 23))
    path = tmp_path / "flipped.h5"
    refused = 0
    for k in offsets:
        bad = bytearray(good)
        bad[k] ^= 0x5A
        path.write_bytes(bad)
        try:
            load_rve(path)
        except InputError as exc:
            assert str(path) in str(exc) and "\n" not in str(exc), str(exc)
            refused += 1
    assert refused > 10


# ------------------------------------------------------------------ scene TOML


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return (
            "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        )
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise AssertionError(type(v))


SCENE_VALUES = st.recursive(
    st.one_of(
        NUMBERS,
        st.booleans(),
        st.text(max_size=8),
        st.sampled_from(["example", "native", "lammps", "default", "", "no/such.h5"]),
    ),
    lambda inner: st.one_of(
        st.lists(inner, max_size=5), st.dictionaries(st.text(max_size=4), inner, max_size=2)
    ),
    max_leaves=6,
)


@st.composite
def scenes(draw):
    from workflows.scenes.slope.scene import SCHEMA

    sections = {}
    for section in draw(st.lists(st.sampled_from([*SCHEMA, "wind"]), max_size=4, unique=True)):
        keys = list(SCHEMA.get(section, {})) + ["typo"]
        chosen = draw(st.lists(st.sampled_from(keys), max_size=4, unique=True))
        sections[section] = {k: draw(SCENE_VALUES) for k in chosen}
    sections.setdefault("material", {}).setdefault("rve", "example")
    lines = []
    for section, table in sections.items():
        lines.append(f"[{section}]")
        lines += [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


@FUZZ
@given(text=scenes())
def test_scene_reader_gives_a_scene_or_an_input_error(tmp_path, text):
    from workflows.scenes.slope.scene import Scene, load_scene

    path = tmp_path / "scene.toml"
    path.write_text(text)
    scene = _expect_valid_or_input_error(load_scene, path)
    if scene is not None:
        assert isinstance(scene, Scene) and scene.divisions.n_elements >= 1


@FUZZ
@given(text=st.text(max_size=200))
def test_scene_reader_on_random_text(tmp_path, text):
    from workflows.scenes.slope.scene import load_scene

    path = tmp_path / "scene.toml"
    path.write_bytes(text.encode("utf-8", "surrogatepass"))
    _expect_valid_or_input_error(load_scene, path)


# ------------------------------------------------------------------ grain sizes CSV

CELLS = st.one_of(
    NUMBERS.map(repr),
    st.sampled_from(["", " ", "#", "nan", "inf", "-1", "0", "100", "1e-300", "1_0", '"3"']),
    st.text(max_size=4),
)


@FUZZ
@given(
    rows=st.lists(st.lists(CELLS, min_size=0, max_size=3), max_size=8),
    header=st.booleans(),
)
def test_sieve_curve_reader_gives_a_curve_or_an_input_error(tmp_path, rows, header):
    from rve_gen.psd import SieveCurve, load_sieve_curve

    text = ("aperture_mm,passing_percent\n" if header else "") + "\n".join(
        ",".join(r) for r in rows
    )
    path = tmp_path / "curve.csv"
    path.write_bytes(text.encode("utf-8", "surrogatepass"))
    curve = _expect_valid_or_input_error(load_sieve_curve, path)
    if curve is not None:
        assert isinstance(curve, SieveCurve)
        assert np.all(np.diff(curve.aperture_mm) > 0) and np.all(
            np.diff(curve.passing_percent) >= 0
        )
        assert curve.passing_percent[0] == 0.0 and curve.passing_percent[-1] == 100.0


@FUZZ
@given(
    points=st.lists(st.tuples(st.floats(1e-3, 10.0), st.floats(0.0, 100.0)), min_size=2, max_size=6)
)
def test_sieve_curves_that_load_can_be_sampled(tmp_path, points):
    """A curve the reader accepts is one the generator can use."""
    from rve_gen.psd import load_sieve_curve, sample_radii

    rows = sorted(points)
    rows = [(rows[0][0], 0.0), *rows[1:-1], (rows[-1][0], 100.0)]
    path = tmp_path / "curve.csv"
    path.write_text("\n".join(f"{a!r},{p!r}" for a, p in rows))
    curve = _expect_valid_or_input_error(load_sieve_curve, path)
    if curve is not None:
        r = sample_radii(curve, 20, np.random.default_rng(0))
        assert r.shape == (20,) and np.all(np.isfinite(r)) and np.all(r > 0)


# ------------------------------------------------------------------ LAMMPS data

TOKENS = st.sampled_from(
    [
        "nan",
        "inf",
        "-inf",
        "-1",
        "0",
        "1e400",
        "1e-300",
        "abc",
        "",
        "99999999999",
        "2.5",
        "#",
        "Atoms",
    ]
)


@pytest.fixture(scope="module")
def data_text(tmp_path_factory):
    from coupler.lammps.data import write_lammps_data

    path = tmp_path_factory.mktemp("data") / "example.data"
    write_lammps_data(load_rve(example_rve_path()), path)
    return path.read_text()


@st.composite
def mutations(draw, tokens=TOKENS):
    ops = []
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["token", "drop", "dup", "cut"]))
        ops.append((kind, draw(st.integers(0, 10**6)), draw(st.integers(0, 10**6)), draw(tokens)))
    return ops


def _mutate(text: str, ops) -> str:
    lines = text.splitlines()
    for kind, a, b, token in ops:
        if not lines:
            break
        k = a % len(lines)
        if kind == "token":
            words = lines[k].split()
            if words:
                words[b % len(words)] = token
            lines[k] = " ".join(words)
        elif kind == "drop":
            del lines[k]
        elif kind == "dup":
            lines.insert(k, lines[b % len(lines)])
        else:
            lines = lines[: k + 1]
    return "\n".join(lines) + "\n"


@pytest.mark.lammps
@settings(FUZZ, max_examples=max(1, 2 * EXAMPLES // 3))
@given(ops=mutations())
def test_lammps_data_reader_gives_an_rve_or_an_input_error(tmp_path, data_text, ops):
    pytest.importorskip("lammps")
    from coupler.lammps.data import read_lammps_data

    path = tmp_path / "fuzz.data"
    path.write_text(_mutate(data_text, ops))
    rve = _expect_valid_or_input_error(read_lammps_data, path)
    if rve is not None:
        assert isinstance(rve, RVE) and np.all(rve.radii > 0) and rve.kn > 0


# ------------------------------------------------------------------ gmsh .msh

MSH_FILES = [Path(__file__).parent / "data" / f"specimen_v{v}.msh" for v in ("22", "41")]
MSH_TOKENS = st.one_of(
    TOKENS,
    st.sampled_from(["2", "3", "4", "15", "-3", "1e19", "2**70", "$EndNodes", "$Nodes", '"x"']),
    st.integers(-(2**70), 2**70).map(str),
)


@FUZZ
@given(ops=mutations(MSH_TOKENS), which=st.integers(0, 1))
def test_gmsh_reader_gives_a_mesh_or_an_input_error(tmp_path, ops, which):
    from coupler.macro.gmsh import read_gmsh

    path = tmp_path / "fuzz.msh"
    path.write_text(_mutate(MSH_FILES[which].read_text(), ops))
    m = _expect_valid_or_input_error(read_gmsh, path)
    if m is not None:
        c = m.nodes[m.cells]
        a, b = np.roll(c, -1, axis=1) - c, np.roll(c, 1, axis=1) - c
        assert np.all(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0] > 0)  # counter-clockwise
        assert np.array_equal(np.unique(m.cells), np.arange(len(m.nodes)))  # no unused node


@FUZZ
@given(data=st.binary(max_size=400), keep=st.integers(0, 3000), which=st.integers(0, 1))
def test_gmsh_reader_on_truncated_or_random_bytes(tmp_path, data, keep, which):
    from coupler.macro.gmsh import read_gmsh

    path = tmp_path / "fuzz.msh"
    path.write_bytes(MSH_FILES[which].read_bytes()[:keep] + data)
    _expect_valid_or_input_error(read_gmsh, path)


# ------------------------------------------------------------------ biaxial and footing scenes

SCENE_MODULES = ("workflows.scenes.biaxial.scene", "workflows.scenes.footing.scene")


@st.composite
def scene_files(draw, module: str):
    """A TOML text over ``module``'s SCHEMA: some keys odd, a typo, an unknown section."""
    import importlib

    schema = importlib.import_module(module).SCHEMA
    lines = []
    for section in draw(st.lists(st.sampled_from([*schema, "wind"]), max_size=4, unique=True)):
        keys = list(schema.get(section, {})) + ["typo"]
        lines.append(f"[{section}]")
        for k in draw(st.lists(st.sampled_from(keys), max_size=4, unique=True)):
            lines.append(f"{json.dumps(k)} = {_toml_value(draw(SCENE_VALUES))}")
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("module", SCENE_MODULES)
@settings(FUZZ, max_examples=max(1, EXAMPLES // 2))
@given(data=st.data())
def test_biaxial_and_footing_scene_files_give_a_scene_or_an_input_error(tmp_path, module, data):
    import importlib

    path = tmp_path / "scene.toml"
    path.write_text(data.draw(scene_files(module)))
    scene = _expect_valid_or_input_error(importlib.import_module(module).load_scene, path)
    if scene is not None:
        assert len(scene.mesh().cells) >= 1
