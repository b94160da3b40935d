"""``twoscale rve eval``: JSON output and one-line errors with exit code 2."""

import json
import subprocess
import sys

import numpy as np
import pytest
from brute_force import brute_force_response

from coupler.rve import RVE, example_rve_path, load_rve, save_rve
from workflows.cli import main

EXAMPLE = str(example_rve_path())


def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "workflows.cli", *args], capture_output=True, text=True
    )


@pytest.mark.parametrize(
    "F",
    [
        [[0.7, 0.3], [-0.4, 0.9]],  # rotation and shear
        [[1.0, 0.0], [0.0, 0.6]],  # uniaxial compression to J = 0.6
        [[0.0, -0.8], [0.75, 0.0]],  # 90 degree rotation with compression to J = 0.6
        [[-0.77, -0.05], [0.02, -0.78]],  # 179 degree rotation with compression
    ],
)
def test_eval_prints_json_matching_brute_force(capsys, F):
    F = np.array(F)
    # --F=... : a leading minus sign would otherwise read as an option
    assert (
        main(["rve", "eval", EXAMPLE, "--F=" + ",".join(repr(v) for v in F.ravel().tolist())]) == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"engine", "energy", "P", "A", "contacts", "units"}
    assert out["engine"] == "native" and out["units"] == {"energy": "Pa", "P": "Pa", "A": "Pa"}
    rve = load_rve(EXAMPLE)
    W, P, A, n = brute_force_response(rve.positions, rve.radii, rve.cell, rve.kn, F, 1)
    assert out["contacts"] == n
    assert abs(out["energy"] - W) <= 1e-10 * W
    assert np.max(np.abs(np.array(out["P"]) - P)) <= 1e-10 * np.max(np.abs(P))
    assert np.max(np.abs(np.array(out["A"]) - A)) <= 1e-10 * np.max(np.abs(A))


def test_eval_of_a_3d_rve_takes_nine_values(capsys, tmp_path):
    rng = np.random.default_rng(4)
    H = np.diag([2.0, 1.8, 1.9])
    X, r = rng.random((10, 3)) @ H.T, rng.uniform(0.4, 0.5, 10)
    path = save_rve(RVE(X, r, H, 5.0), tmp_path / "rve3.h5")
    F = np.array([[0.95, 0.05, 0.0], [0.0, 0.97, 0.02], [0.03, 0.0, 0.93]])
    assert (
        main(["rve", "eval", str(path), "--F", ",".join(repr(v) for v in F.ravel().tolist())]) == 0
    )
    out = json.loads(capsys.readouterr().out)
    W, P, A, n = brute_force_response(X, r, H, 5.0, F, 1)
    assert out["contacts"] == n > 0
    assert np.max(np.abs(np.array(out["A"]) - A)) <= 1e-10 * np.max(np.abs(A))
    assert run_cli("rve", "eval", str(path), "--F", "1,0,0,1").returncode == 2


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
        (["--F", "1e-3,0,0,1e-3"], "too extreme"),  # the engine refuses it: still the user's F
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


@pytest.mark.parametrize(
    "args",
    [
        ["rve", "generate", "--particles", "10", "--seed", "1", "-o", "/proc/no/x.h5"],
        ["rve", "sets", "--out", "/proc/no"],
        ["slope", "--engine", "native", "--out", "/proc/no"],
    ],
)
def test_unwritable_output_fails_at_once_with_one_line_exit_2(args):
    res = run_cli(*args)
    assert res.returncode == 2 and not res.stdout
    assert res.stderr.count("\n") == 1 and "/proc/no" in res.stderr


def test_negative_leading_F_is_accepted_without_the_equals_sign(capsys):
    # F = -I is a valid F (a rotation by 180 degrees); argparse used to read -1,... as an option
    assert main(["rve", "eval", EXAMPLE, "--F", "-1,0,0,-1"]) == 0
    out = json.loads(capsys.readouterr().out)
    rve = load_rve(EXAMPLE)
    W, P, A, n = brute_force_response(rve.positions, rve.radii, rve.cell, rve.kn, -np.eye(2), 1)
    assert out["contacts"] == n and abs(out["energy"] - W) <= 1e-10 * W
    assert np.max(np.abs(np.array(out["P"]) - P)) <= 1e-10 * np.max(np.abs(P))


@pytest.mark.parametrize(
    "args, message",
    [
        (["rve", "eval", EXAMPLE, "--F", "1_0,0,0,1"], "numbers"),
        (["rve", "generate", "--particles", "1_0", "--seed", "1", "-o", "x.h5"], "not an integer"),
        (["rve", "generate", "--particles", "10", "--seed", "1", "--kn", "1_0", "-o", "x.h5"], ""),
        (["rve", "crosscheck", EXAMPLE, "--tolerance", "1_0"], "not a number"),
        (["slope", "--steps", "2_0"], "not an integer"),
    ],
)
def test_digit_separators_are_not_numbers(args, message, tmp_path):
    res = subprocess.run(
        [sys.executable, "-m", "workflows.cli", *args], capture_output=True, text=True, cwd=tmp_path
    )
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and message in res.stderr
    assert "_" in res.stderr and not list(tmp_path.iterdir())


def test_a_folder_given_as_an_rve_says_it_is_a_folder(tmp_path):
    for name in ("rve.h5", "rve.data"):
        folder = tmp_path / name
        folder.mkdir()
        res = run_cli("rve", "eval", str(folder), "--F", "1,0,0,1")
        assert res.returncode == 2 and res.stderr.count("\n") == 1
        assert "is a folder" in res.stderr and "no such file" not in res.stderr
    res = run_cli("slope", "--rve", str(tmp_path / "rve.h5"), "--engine", "native", "--steps", "1")
    assert res.returncode == 2 and "is a folder" in res.stderr
    # the same for the other files a user names: a scene, a sieve curve
    res = run_cli("slope", "--scene", str(tmp_path), "--engine", "native")
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "is a folder" in res.stderr
    out = tmp_path / "x.h5"
    res = run_cli(
        "rve",
        "generate",
        "--particles",
        "10",
        "--seed",
        "1",
        "--psd",
        str(tmp_path),
        "-o",
        str(out),
    )
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "is a folder" in res.stderr


def test_seed_out_of_range_is_refused_before_any_generation(tmp_path):
    out = tmp_path / "rve.h5"
    for seed in (str(2**64), str(2**63)):
        res = run_cli("rve", "generate", "--particles", "10", "--seed", seed, "-o", str(out))
        assert res.returncode == 2 and res.stderr.count("\n") == 1 and "seed" in res.stderr
        assert "inserted" not in res.stderr and not out.exists()


# ------------------------------------------------------------ --F-file

F_ROWS = np.array([[1.0, 0.0, 0.0, 0.98], [0.97, 0.02, -0.01, 0.99], [0.0, -0.99, 0.99, 0.0]])


def _check_rows(lines, rows):
    rve = load_rve(EXAMPLE)
    assert len(lines) == len(F_ROWS)
    for line, row, Fr in zip(lines, rows, F_ROWS, strict=True):
        out = json.loads(line)
        assert out["row"] == row and out["F"] == Fr.reshape(2, 2).tolist()
        W, P, A, n = brute_force_response(rve.positions, rve.radii, rve.cell, rve.kn,
                                          Fr.reshape(2, 2), 1)  # fmt: skip
        assert out["contacts"] == n and abs(out["energy"] - W) <= 1e-10 * W
        assert np.max(np.abs(np.array(out["P"]) - P)) <= 1e-10 * np.max(np.abs(P))
        assert np.max(np.abs(np.array(out["A"]) - A)) <= 1e-10 * np.max(np.abs(A))


def test_F_file_csv_gives_one_json_line_per_F(tmp_path, capsys):
    path = tmp_path / "F.csv"
    body = "\n".join(",".join(repr(v) for v in r) for r in F_ROWS.tolist())
    path.write_text("# F11,F12,F21,F22\n" + body.replace("\n", "\n\n", 1) + "\n")
    assert main(["rve", "eval", EXAMPLE, "--F-file", str(path)]) == 0
    _check_rows(capsys.readouterr().out.splitlines(), [2, 4, 5])  # comment and blank skipped


def test_F_file_npy_is_told_by_content_not_name(tmp_path, capsys):
    path = tmp_path / "gradients.dat"  # a .npy array under another name
    with open(path, "wb") as fh:
        np.save(fh, F_ROWS)
    assert main(["rve", "eval", EXAMPLE, "--F-file", str(path)]) == 0
    _check_rows(capsys.readouterr().out.splitlines(), [1, 2, 3])


@pytest.mark.parametrize(
    "content, message",
    [
        ("# nothing\n", "no deformation gradient"),
        (np.ones((2, 3)), "shape (m, 4)"),
    ],
)
def test_bad_F_file_exits_2_in_one_line(tmp_path, content, message):
    path = tmp_path / "F.in"
    if isinstance(content, str):
        path.write_text(content)
    else:
        with open(path, "wb") as fh:
            np.save(fh, content)
    res = run_cli("rve", "eval", EXAMPLE, "--F-file", str(path))
    assert res.returncode == 2, res.stderr
    assert message in res.stderr and res.stderr.count("\n") == 1 and not res.stdout


@pytest.mark.parametrize(
    "content, bad, message",
    [
        ("1,0,0,1\n1,0,0\n", 2, "needs 4"),
        ("1,0,0,1\n\n1,0,0,nan\n", 3, "values must be finite"),
        ("1,0,0,x\n0.99,0,0,1\n", 1, "values must be numbers"),
        ("1,0,0,1\n1,1,1,1\n", 2, "must have det F > 0"),
        (np.array([[1.0, 0, 0, 1], [1, 0, 0, -1]]), 2, "must have det F > 0"),
        (np.array([[1.0, 0, 0, 1], [1e-3, 0, 0, 1e-3]]), 2, "too extreme"),  # the engine
    ],
)
def test_a_refused_row_of_an_F_file_keeps_the_other_rows(tmp_path, content, bad, message):
    """Failed before the fix: one refused row suppressed every other row's output."""
    path = tmp_path / "F.in"
    if isinstance(content, str):
        path.write_text(content)
    else:
        with open(path, "wb") as fh:
            np.save(fh, content)
    res = run_cli("rve", "eval", EXAMPLE, "--F-file", str(path), "--no-tangent")
    assert res.returncode == 2, res.stderr
    assert res.stderr.count("\n") == 1 and f"row {bad} refused" in res.stderr
    assert message in res.stderr
    lines = [json.loads(line) for line in res.stdout.splitlines()]
    assert len(lines) == 2 and [x["row"] for x in lines] == sorted(x["row"] for x in lines)
    (err,) = [x for x in lines if "error" in x]
    (ok,) = [x for x in lines if "error" not in x]
    assert err["row"] == bad and message in err["error"] and set(err) == {"row", "error"}
    rve = load_rve(EXAMPLE)
    W, P, _, n = brute_force_response(rve.positions, rve.radii, rve.cell, rve.kn,
                                      np.array(ok["F"]), 1)  # fmt: skip
    assert ok["contacts"] == n and abs(ok["energy"] - W) <= 1e-10 * W


def test_F_file_that_is_a_folder_says_so(tmp_path):
    res = run_cli("rve", "eval", EXAMPLE, "--F-file", str(tmp_path))
    assert res.returncode == 2 and res.stderr.count("\n") == 1
    assert "is a folder" in res.stderr and "no such file" not in res.stderr


@pytest.mark.parametrize("value", ["-inf", "-Infinity", "-nan"])
def test_negative_non_finite_F_reaches_the_finite_check(value):
    """Failed before the fix: argparse read ``-inf`` as an option ("expected one argument")."""
    res = run_cli("rve", "eval", EXAMPLE, "--F", f"{value},0,0,1")
    assert res.returncode == 2 and res.stderr.count("\n") == 1
    assert "must be finite" in res.stderr, res.stderr


def test_F_and_F_file_exclude_each_other(tmp_path):
    path = tmp_path / "F.csv"
    path.write_text("1,0,0,1\n")
    res = run_cli("rve", "eval", EXAMPLE, "--F", "1,0,0,1", "--F-file", str(path))
    assert res.returncode == 2 and "not allowed with" in res.stderr
    res = run_cli("rve", "eval", EXAMPLE, "--F-file", str(tmp_path / "absent.csv"))
    assert res.returncode == 2 and "no such file" in res.stderr


def test_slope_without_out_says_that_nothing_is_saved(monkeypatch, capsys, tmp_path):
    import workflows.scenes.slope.run

    seen = {}

    def fake_run(scene, out_dir=None, progress=print, **options):  # restart, comm
        seen["out_dir"] = out_dir
        return type("Run", (), {"timings": {"total": 1.0}})

    monkeypatch.setattr(workflows.scenes.slope.run, "run_slope", fake_run)
    monkeypatch.chdir(tmp_path)
    assert main(["slope", "--engine", "native"]) == 0
    err = capsys.readouterr().err
    assert seen["out_dir"] is None and not any(tmp_path.iterdir())
    assert err.count("nothing is saved") == 2 and "--out DIR" in err  # before and after the run


def test_eval_takes_the_package_rve_names_from_any_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["rve", "eval", "example", "--F", "1,0,0,0.98", "--no-tangent"]) == 0
    by_name = json.loads(capsys.readouterr().out)
    assert main(["rve", "eval", EXAMPLE, "--F", "1,0,0,0.98", "--no-tangent"]) == 0
    assert by_name == json.loads(capsys.readouterr().out)
    save_rve(RVE([[0.25, 0.25]], [0.3], np.eye(2), 1.0), tmp_path / "example")
    assert main(["rve", "eval", "example", "--F", "1,0,0,0.98", "--no-tangent"]) == 0
    assert json.loads(capsys.readouterr().out)["contacts"] == 0  # a file of that name wins


ENGINES = [
    pytest.param([], id="native"),
    pytest.param(["--engine", "lammps"], id="lammps", marks=pytest.mark.lammps),
    pytest.param(["--kinematics", "relaxed"], id="relaxed"),
    pytest.param(
        ["--kinematics", "relaxed", "--engine", "lammps"], id="lammps-relaxed",
        marks=pytest.mark.lammps,
    ),
]  # fmt: skip


@pytest.mark.parametrize("options", ENGINES)
@pytest.mark.parametrize(
    "F, message",
    [
        ("1e-20,0,0,1e20", "too extreme"),  # native: image bounds overflowed, W = P = 0
        ("1e-8,0,0,1e8", "too extreme"),  # native: hung, unbounded memory (det F = 1)
        ("1e308,0,0,1e308", "too large"),  # native, relaxed: tracebacks
        ("1,1e18,0,1", "ill-conditioned"),  # native: 7 contacts of round-off; LAMMPS: traceback
        ("1,0,1e18,1", "ill-conditioned"),
        ("1e-160,0,0,1e-160", "too small"),  # det F = 1e-320: det(F H) underflowed to 0
        ("5e-324,0,0,1", "too small"),
    ],
)
def test_extreme_F_is_refused_by_every_engine_in_one_line_at_once(F, message, options):
    """Failed before the fix: a silent W = P = 0 (1e-20), a hang (1e-8), tracebacks (1e308,
    the shear by 1e18 in LAMMPS) and a numpy warning printed before a refusal."""
    args = ["rve", "eval", EXAMPLE, "--no-tangent", "--F", F, *options]
    # a hang fails the test (subprocess.run kills the command after the timeout)
    res = subprocess.run(
        [sys.executable, "-m", "workflows.cli", *args], capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 2, res.stderr
    assert res.stderr.startswith("twoscale: error: ") and res.stderr.count("\n") == 1
    assert message in res.stderr and "limit" in res.stderr and not res.stdout


@pytest.mark.parametrize("options", ENGINES[:2])
def test_F_file_rows_at_extreme_F_are_refused_and_the_others_answered(tmp_path, options):
    path = tmp_path / "F.csv"
    path.write_text("0.99,0,0,0.99\n1e-20,0,0,1e20\n1e-8,0,0,1e8\n1e308,0,0,1e308\n")
    res = run_cli("rve", "eval", EXAMPLE, "--no-tangent", "--F-file", str(path), *options)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "rows 2, 3, 4" in res.stderr
    lines = [json.loads(line) for line in res.stdout.splitlines()]
    assert [x["row"] for x in lines] == [1, 2, 3, 4]
    assert lines[0]["contacts"] > 0 and all("error" in x for x in lines[1:])


def _h5_with_kn(tmp, kn):
    import h5py

    path = save_rve(load_rve(EXAMPLE), tmp / "r.h5")
    with h5py.File(path, "r+") as f:
        f.attrs["kn"] = kn
    return str(path)


@pytest.mark.parametrize(
    "make, kn_option",
    [
        (lambda tmp: EXAMPLE, ["--kn", "1.7e308"]),  # the CLI option
        (lambda tmp: EXAMPLE, ["--kn", "inf"]),
        (lambda tmp: _h5_with_kn(tmp, 1.7e308), []),  # the RVE file's attribute
        pytest.param(
            lambda tmp: _data_file_with_title_kn(tmp, "1.7e308"), [], marks=pytest.mark.lammps
        ),
    ],
)
def test_kn_beyond_its_bound_is_refused_in_one_line_naming_the_bound(tmp_path, make, kn_option):
    """Failed before the fix: kn = 1.7e308 printed Infinity and NaN (not JSON), exit 0."""
    path = make(tmp_path)
    for engine in ("native", "lammps"):
        res = run_cli("rve", "eval", path, "--F", "0.9,0,0,0.9", "--engine", engine, *kn_option)
        assert res.returncode == 2 and res.stderr.count("\n") == 1 and not res.stdout
        assert "kn must be a positive number of at most 1e+100" in res.stderr
        if not kn_option:
            assert path in res.stderr


def _data_file_with_title_kn(tmp, kn):
    from coupler.lammps.data import write_lammps_data

    path = write_lammps_data(load_rve(EXAMPLE), tmp / "r.data")
    path.write_text(path.read_text().replace("kn=28000000.0", f"kn={kn}", 1))
    return str(path)


def test_kn_at_its_bound_is_answered_finite_by_both_engines(capsys):
    out = {}
    for engine in ("native", "lammps"):
        assert main(["rve", "eval", EXAMPLE, "--kn", "1e100", "--F", "0.9,0,0,0.9",
                     "--engine", engine]) == 0  # fmt: skip
        out[engine] = json.loads(capsys.readouterr().out)
    P = [np.array(out[e]["P"]) for e in out]
    assert np.all(np.isfinite(P)) and np.max(np.abs(P[0] - P[1])) <= 1e-12 * np.max(np.abs(P[0]))


def test_a_non_finite_answer_is_a_refused_row_never_nan_in_the_json(tmp_path, monkeypatch, capsys):
    """The JSON the CLI prints never holds Infinity or NaN: a row whose answer is not finite
    is refused in its line, a single F in one stderr line (exit 2)."""
    import workflows.cli.cmd_rve_eval as cmd
    from coupler.errors import TwoscaleError
    from coupler.micro.engine import MicroResponse
    from workflows.cli.common import print_json

    real = cmd.make_engine

    class InfiniteAt098:
        def __init__(self, engine):
            self.engine, self.name = engine, engine.name

        def evaluate(self, F, *, tangent=True):
            res = self.engine.evaluate(F, tangent=tangent)
            W = np.where(F[:, 0, 0] == 0.98, np.inf, res.energy)
            return MicroResponse(W, res.first_piola, res.tangent, res.contacts)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.engine.close()

    def strict(text):  # json.loads reads NaN and Infinity unless told not to
        return json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in the JSON"))

    monkeypatch.setattr(cmd, "make_engine", lambda *a, **k: InfiniteAt098(real(*a, **k)))
    path = tmp_path / "F.csv"
    path.write_text("0.99,0,0,0.99\n0.98,0,0,0.98\n")
    assert main(["rve", "eval", EXAMPLE, "--F-file", str(path), "--no-tangent"]) == 2
    out, err = capsys.readouterr()
    first, second = (strict(line) for line in out.splitlines())
    assert first["contacts"] > 0 and "not finite (energy)" in second["error"]
    assert err.count("\n") == 1 and "row 2 refused" in err
    assert main(["rve", "eval", EXAMPLE, "--F", "0.98,0,0,0.98", "--no-tangent"]) == 2
    out, err = capsys.readouterr()
    assert not out and err.count("\n") == 1 and "answer at this F is not finite" in err
    with pytest.raises(TwoscaleError, match=r"not finite \(P\[1\]\)"):
        print_json({"P": [0.0, float("nan")]})


def test_a_byte_order_mark_at_the_start_of_an_F_file_is_not_part_of_its_first_row(tmp_path, capsys):
    """Failed before the fix: a CSV saved with a BOM (spreadsheets do) refused its first row,
    "F values must be numbers, got '\\ufeff0.99,...'"."""
    plain, marked = tmp_path / "plain.csv", tmp_path / "marked.csv"
    plain.write_text("0.99,0,0,0.99\n1,0.1,0,1\n", encoding="utf-8")
    marked.write_text("0.99,0,0,0.99\n1,0.1,0,1\n", encoding="utf-8-sig")
    assert marked.read_bytes().startswith(b"\xef\xbb\xbf")
    outs = []
    for path in (plain, marked):
        assert main(["rve", "eval", EXAMPLE, "--F-file", str(path), "--no-tangent"]) == 0
        outs.append(capsys.readouterr().out)
    assert outs[0] == outs[1] and len(outs[0].splitlines()) == 2
