"""``contact.fire_fallback``: the frictional FIRE fallback (docs/friction.md) from a scene file.

Off by default (the engine is made as before: no keyword), a boolean, only with
friction (mu > 0); a bad value is one line, exit 2 from the CLI.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from coupler.errors import InputError
from coupler.micro import make_engine
from workflows.run.runner import engine_kwargs, settings_rve
from workflows.scenes.footing.scene import load_scene as load_footing
from workflows.scenes.slope.scene import load_scene as load_slope

FRICTION = {"solver.kinematics": "relaxed", "solver.engine": "native", "contact.mu": 0.5}


@pytest.mark.parametrize("load", [load_slope, load_footing])
def test_off_by_default_and_left_out_of_the_engine_keywords(load):
    settings = load(None, {**FRICTION, "material.rve": "example"}).settings
    assert settings.fire_fallback is False
    assert "fire_fallback" not in engine_kwargs(settings, settings_rve(settings))


@pytest.mark.parametrize("load", [load_slope, load_footing])
def test_the_scene_key_reaches_the_frictional_engine(load):
    scene = load(None, {**FRICTION, "material.rve": "example", "contact.fire_fallback": True})
    settings = scene.settings
    assert settings.fire_fallback is True
    rve = settings_rve(settings)
    kwargs = engine_kwargs(settings, rve)
    assert kwargs["fire_fallback"] is True
    with make_engine(settings.engine, rve, **kwargs) as engine:
        assert engine.fire_fallback is True
    off = load(None, {**FRICTION, "material.rve": "example", "contact.fire_fallback": False})
    with make_engine(off.settings.engine, rve, **engine_kwargs(off.settings, rve)) as engine:
        assert engine.fire_fallback is False


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({**FRICTION, "contact.fire_fallback": 1}, "contact.fire_fallback"),
        ({**FRICTION, "contact.fire_fallback": "yes"}, "contact.fire_fallback"),
        ({"contact.fire_fallback": True}, "needs contact.mu > 0"),
    ],
)
@pytest.mark.parametrize("load", [load_slope, load_footing])
def test_a_bad_value_or_no_friction_is_a_one_line_error(load, overrides, message):
    with pytest.raises(InputError, match=message) as info:
        _ = load(None, {**overrides, "material.rve": "example"}).settings
    assert "\n" not in str(info.value)


def test_a_frictionless_engine_refuses_the_fallback():
    from coupler.rve import example_rve_path, load_rve

    with pytest.raises(InputError, match="fire_fallback: the FIRE fallback is the frictional"):
        make_engine("native", load_rve(example_rve_path()), fire_fallback=True)


def test_the_cli_refuses_it_without_friction_in_one_line_exit_2(tmp_path):
    cmd = [sys.executable, "-m", "workflows.cli", "run", "slope", "--set"]
    res = subprocess.run(
        [*cmd, "contact.fire_fallback=true"], capture_output=True, text=True, cwd=tmp_path
    )
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "contact.fire_fallback" in lines[0], res.stderr
