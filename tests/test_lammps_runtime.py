"""Rendering of the LAMMPS templates (coupler.lammps.runtime); no LAMMPS needed."""

import pytest

from coupler.lammps.runtime import Template, command_lines, load_template, render_template

TEXT = """# a comment
variable a equal {{v}}*2   # trailing comment
print "${a} {literal} {{ w }}" &
      screen no
"""


def test_commands_strip_comments_and_join_continuations():
    assert command_lines(TEXT) == [
        "variable a equal {{v}}*2",
        'print "${a} {literal} {{ w }}" screen no',
    ]


def test_fast_command_rendering_equals_text_rendering():
    t = Template("t", TEXT)
    params = dict(v=0.1 + 0.2, w="z")
    assert t.render_commands(**params) == command_lines(t.render(**params))
    assert t.render_commands(**params)[0] == "variable a equal 0.30000000000000004*2"
    assert "{literal}" in t.render_commands(**params)[1]


def test_missing_or_unused_parameters_are_programming_errors():
    t = Template("t", TEXT)
    with pytest.raises(ValueError, match="missing"):
        t.render_commands(v=1.0)
    with pytest.raises(ValueError, match="unused"):
        t.render(v=1.0, w="z", extra=3)


def test_shipped_templates_load_and_name_their_placeholders():
    setup = load_template("rve_setup")
    assert setup.placeholders and render_template is not None
    with pytest.raises(ValueError):
        render_template("rve_setup")
