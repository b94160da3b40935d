"""The engine registry (coupler/micro/registry.py): one table for names, options, partners."""

from __future__ import annotations

import pytest

from coupler.errors import InputError
from coupler.micro import ENGINES, make_engine
from coupler.micro import registry as R
from coupler.micro.affine.native import NativeEngine


def test_every_registered_engine_loads_its_class_lazily():
    assert ENGINES == R.names()
    assert {"native", "lammps"} <= set(ENGINES)
    for name in R.names():
        for kin in R.kinematics_of(name):
            spec = R.lookup(name, kin)
            assert spec.name == name and spec.kinematics == kin
            assert isinstance(spec.load(), type)


def test_partners_are_mutual_for_affine():
    assert R.partner("native") == "lammps" and R.partner("lammps") == "native"


def test_make_engine_passes_options_and_refuses_unknown_ones_in_one_line(rve):
    e = make_engine("native", rve, kernel="generic")
    assert isinstance(e, NativeEngine) and e.kernel == "generic"
    with pytest.raises(InputError, match=r"no option 'kernl'; its options: kernel$"):
        make_engine("native", rve, kernl="generic")
    with pytest.raises(InputError, match="unknown kernel 'fast'"):
        make_engine("native", rve, kernel="fast")
    with pytest.raises(InputError, match="unknown engine 'yade'; choose one of native, lammps"):
        make_engine("yade", rve)


def test_a_registered_engine_is_made_by_name(rve):
    spec = R.EngineSpec("native-copy", "affine", "coupler.micro.affine.native:NativeEngine", {})
    try:
        R.register(spec)
        assert isinstance(make_engine("native-copy", rve), NativeEngine)
        assert "native-copy" in R.names()
    finally:
        R._REGISTRY.pop(("native-copy", "affine"))
    assert "native-copy" not in R.names()
