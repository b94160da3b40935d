"""``twoscale rve eval``: JSON output and one-line errors with exit code 2."""

import json
import subprocess
import sys

import numpy as np
import pytest
from brute_force import brute_force_response

from coupler.cli import main
from coupler.rve import example_rve_path, load_rve

EXAMPLE = str(example_rve_path())


def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "coupler.cli", *args], capture_output=True, text=True
    )


def test_eval_prints_json_matching_brute_force(capsys):
    assert main(["rve", "eval", EXAMPLE, "--F", "0.7,0.3,-0.4,0.9"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"engine", "energy", "P", "A", "contacts"} and out["engine"] == "native"
    rve = load_rve(EXAMPLE)
    F = np.array([[0.7, 0.3], [-0.4, 0.9]])
    W, P, A, n = brute_force_response(rve.positions, rve.radii, rve.cell, rve.kn, F, 1)
    assert out["contacts"] == n
    assert abs(out["energy"] - W) <= 1e-10 * W
    assert np.max(np.abs(np.array(out["P"]) - P)) <= 1e-10 * np.max(np.abs(P))
    assert np.max(np.abs(np.array(out["A"]) - A)) <= 1e-10 * np.max(np.abs(A))


def test_no_tangent_gives_null_A(capsys):
    assert main(["rve", "eval", EXAMPLE, "--F", "1,0,0,0.98", "--no-tangent"]) == 0
    assert json.loads(capsys.readouterr().out)["A"] is None


@pytest.mark.parametrize(
    "args, message",
    [
        (["--F", "1,0,0"], "needs 4"),
        (["--F", "1,0,0,nan"], "finite"),
        (["--F", "1,0,0,inf"], "finite"),
        (["--F", "1,0,0,x"], "numbers"),
        (["--F", "1,0,0,-1"], "det F"),
        (["--F", "1,1,1,1"], "det F"),
    ],
)
def test_bad_F_exits_2_with_one_line(args, message):
    res = run_cli("rve", "eval", EXAMPLE, *args)
    assert res.returncode == 2
    assert message in res.stderr and res.stderr.count("\n") == 1 and not res.stdout


def test_bad_file_exits_2_with_one_line(tmp_path):
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"\x00garbage")
    for path in (str(junk), str(tmp_path / "absent.h5")):
        res = run_cli("rve", "eval", path, "--F", "1,0,0,1")
        assert res.returncode == 2 and res.stderr.count("\n") == 1 and path in res.stderr


def test_unknown_engine_and_missing_F_exit_2():
    assert run_cli("rve", "eval", EXAMPLE, "--F", "1,0,0,1", "--engine", "x").returncode == 2
    assert run_cli("rve", "eval", EXAMPLE).returncode == 2
