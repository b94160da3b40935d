"""The contact law along a prescribed two-disc path (``twoscale contact path``,
coupler/micro/contact/path.py): the LAMMPS convention against LAMMPS itself, the project
convention's objectivity, the difference between the two, dissipation and the Coulomb
limit, and the command line (docs/friction.md, "The contact law along a path")."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from coupler.micro.contact.law import ContactLaw
from coupler.micro.contact.path import PathState, read_path, run_path
from workflows.cli import main

RI, RJ = 1.0e-3, 0.6e-3  # unequal radii [m]
LAW = ContactLaw(kn=1e6, kt=5e5, mu=0.4)  # kn, kt [N/m^2]
#: the LAMMPS convention agrees with the wheel bit for bit; this leaves room for a build
#: that contracts to fused multiply-adds (relative to the path's force scale)
LAMMPS_TOLERANCE = 1e-14
HEADER = "xi,yi,thetai,xj,yj,thetaj"
CONVENTIONS = ("lammps", "project")


def _state(xi, yi, ti, xj, yj, tj) -> PathState:
    return PathState(np.array([[xi, yi], [xj, yj]], dtype=float), np.array([ti, tj], dtype=float))


def path_a() -> list[PathState]:
    """Normal loading, stick then slip with both discs turning, creep (the branch turns by
    ~1e-12 rad a step: below LAMMPS's frame-update threshold), unloading while sliding,
    one step that unloads and reverses (a cap at the new state before the step would make
    it slide), reversal (stick, then slip the other way), separation, re-contact, slip."""
    xj, yj, ti, tj = RI + RJ - 1e-6, 0.0, 0.0, 0.0
    rows = [(xj, yj, ti, tj)]

    def segment(n, dx=0.0, dy=0.0, dti=0.0, dtj=0.0):
        nonlocal xj, yj, ti, tj
        for _ in range(n):
            xj, yj, ti, tj = xj + dx, yj + dy, ti + dti, tj + dtj
            rows.append((xj, yj, ti, tj))

    segment(4, dx=-5e-6)  # overlap 2.1e-5
    segment(16, dy=2e-6, dti=1e-3, dtj=-5e-4)  # stick, slip
    segment(3, dy=1e-15)  # creep
    segment(3, dx=4e-6)  # unload to 9e-6, sliding
    segment(1, dx=2e-6, dy=-1.2e-5)  # unload and reverse at once: sticks (no setup cap)
    segment(10, dy=-3e-6, dtj=1e-3)  # reversal
    segment(2, dx=1e-5)  # apart by 1.1e-5
    segment(3, dx=-8e-6, dy=1e-6, dti=-2e-3)  # re-contact, overlap 1.3e-5
    segment(4, dy=3e-6, dtj=2e-3)
    return [_state(0.0, 0.0, ti, xj, yj, tj) for xj, yj, ti, tj in rows]


def rotated(states, angles, centre=(2e-4, -3e-4)) -> list[PathState]:
    """The path with state k turned rigidly by ``angles[k]`` [rad] about ``centre``: both
    centres and both rotations (theta += angle)."""
    c = np.asarray(centre)
    out = []
    for s, a in zip(states, angles, strict=True):
        Q = _rotation(a)
        out.append(PathState((s.x - c) @ Q.T + c, s.theta + a))
    return out


def _rotation(a: float) -> np.ndarray:
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


def spinning(states, rate=0.1) -> list[PathState]:
    """:func:`rotated` by a superposed rotation that grows by ``rate`` [rad] a state: past
    180 degrees, so that LAMMPS's neighbour list stores the pair the other way round."""
    return rotated(states, [rate * k for k in range(len(states))])


# ------------------------------------------------------------------ against LAMMPS


def _lammps(states):
    return _lammps_law(states, LAW)


def _lammps_law(states, law):
    from coupler.validation.contact_path import lammps_path

    return lammps_path(states, (RI, RJ), law)


def _worst(ours, theirs, same_flags=True):
    from coupler.validation.contact_path import deviations, worst

    rows = deviations(ours, theirs, (RI, RJ))
    if same_flags:
        assert all(r["same_touching"] and r["same_sliding"] for r in rows)
    return worst(rows)[0]


def _covers_the_cases(lines):
    """The path slides and sticks, opens and closes again, and its force changes sign."""
    touching = [ln["touching"] for ln in lines]
    sliding = [ln["sliding"] for ln in lines]
    assert any(sliding) and not all(s for s, t in zip(sliding, touching, strict=True) if t)
    opened = touching.index(False)
    assert touching[0] and any(touching[opened:]) and not all(touching)
    cap = LAW.mu * max(ln["fn"] for ln in lines)
    assert max(ln["ft"] for ln in lines) > 0.3 * cap and min(ln["ft"] for ln in lines) < -0.3 * cap


@pytest.mark.lammps
@pytest.mark.parametrize("superposed", ["none", "spinning"])
def test_lammps_convention_matches_lammps_to_round_off(superposed):
    states = path_a() if superposed == "none" else spinning(path_a())
    theirs = _lammps(states)
    _covers_the_cases(theirs)
    ours = run_path(states, (RI, RJ), LAW, "lammps")
    assert _worst(ours, theirs) <= LAMMPS_TOLERANCE
    for line in theirs:  # LAMMPS itself keeps the Coulomb limit
        assert abs(line["ft"]) <= LAW.mu * line["fn"] * (1.0 + 1e-12)


@pytest.mark.lammps
def test_lammps_convention_matches_lammps_on_a_rigid_rotation_of_a_touching_pair():
    """A pair pressed together and sheared a little, then turned rigidly by 2 pi in 36
    steps: LAMMPS's slip -eps dtheta makes it slide (not objective)."""
    start = [_state(0, 0, 0, RI + RJ - 2e-5, 0, 0), _state(0, 0, 0, RI + RJ - 2e-5, 3e-6, 1e-3)]
    states = start + rotated([start[1]] * 36, [np.pi / 18 * k for k in range(1, 37)])
    theirs = _lammps(states)
    assert theirs[-1]["sliding"] and not theirs[0]["sliding"]
    assert _worst(run_path(states, (RI, RJ), LAW, "lammps"), theirs) <= LAMMPS_TOLERANCE


@pytest.mark.lammps
def test_grazing_contact_opens_and_closes_as_in_lammps():
    """Centres exactly r_i + r_j apart do not touch (LAMMPS: rsq < radsum^2); one ulp
    closer they do, with a new history each time."""
    d0 = RI + RJ
    xs = [d0 - 1e-6, d0, np.nextafter(d0, 0.0), d0, np.nextafter(np.nextafter(d0, 0.0), 0.0)]
    states = [_state(0.0, 0.0, 1e-4 * k, x, 0.0, -1e-4 * k) for k, x in enumerate(xs)]
    theirs = _lammps(states)
    assert [ln["touching"] for ln in theirs] == [False, True, False, True]
    assert _worst(run_path(states, (RI, RJ), LAW, "lammps"), theirs) <= LAMMPS_TOLERANCE
    project = run_path(states, (RI, RJ), LAW, "project")
    assert [ln["touching"] for ln in project] == [False, True, False, True]


@pytest.mark.lammps
def test_a_setup_caps_the_history_and_run_pre_no_has_none():
    """LAMMPS's force computation without history update (tangential.lammps_step with
    update=False): ``run 0`` (a run with its setup) caps the stored history at the mu fn
    of the current state; ``run 0 pre no`` computes nothing (so ``run 1 pre no``, the
    path driver's step, is one step and nothing else)."""
    from coupler.lammps import runtime
    from coupler.micro.contact import tangential

    d0 = RI + RJ
    for setup in ("run 0 post no", "run 0 pre no post no"):
        lmp = runtime.open_lammps()
        try:
            runtime.run_commands(lmp, runtime.render_template(
                "pair_path", xlo=-0.05, xhi=0.05, ylo=-0.05, yhi=0.05, xi=0.0, yi=0.0,
                xj=d0 - 2e-5, yj=0.0, di=2 * RI, dj=2 * RJ, skin=0.8e-3, dt=1.0,
                **LAW.lammps_pair("granular")))  # fmt: skip
            x, v = lmp.numpy.extract_atom("x"), lmp.numpy.extract_atom("v")
            x[1, 1] = v[1, 1] = 3e-5  # slide by 3e-5 in one step: h at the cap
            runtime.run_command_list(lmp, ["run 1 pre no post no"])
            before = lmp.numpy.extract_atom("f")[0, :2].copy()
            v[1, 1] = 0.0
            x[1, 0] = d0 - 1e-5  # half the overlap, at rest
            runtime.run_command_list(lmp, [setup])
            f = lmp.numpy.extract_atom("f")[0, :2].copy()
            x[1, 0] = d0 - 2e-5  # back at the first overlap: one step at rest
            runtime.run_command_list(lmp, ["run 1 pre no post no"])
            after = lmp.numpy.extract_atom("f")[0, :2].copy()
        finally:
            lmp.close()
        _, delta, nx = tangential.lammps_geometry((0.0, 0.0), (d0 - 2e-5, 3e-5), RI, RJ)
        h, _, _ = tangential.lammps_step(
            (0.0, 0.0), nx, (0.0, -3e-5), 0.0, 1.0, LAW.kt, LAW.mu, LAW.kn * delta
        )
        _, delta, nx = tangential.lammps_geometry((0.0, 0.0), (d0 - 1e-5, 3e-5), RI, RJ)
        fn = LAW.kn * delta
        cut, fs, capped = tangential.lammps_step(
            h, nx, (0.0, 0.0), 0.0, 1.0, LAW.kt, LAW.mu, fn, update=False
        )
        if setup == "run 0 post no":
            assert capped and np.hypot(*fs) == pytest.approx(LAW.mu * fn, rel=1e-15)
            assert f.tolist() == [fn * nx[0] + fs[0], fn * nx[1] + fs[1]]  # bit for bit
        else:
            assert np.array_equal(f, before)
            cut = h
        _, delta, nx = tangential.lammps_geometry((0.0, 0.0), (d0 - 2e-5, 3e-5), RI, RJ)
        fn = LAW.kn * delta
        _, fs, _ = tangential.lammps_step(cut, nx, (0.0, 0.0), 0.0, 1.0, LAW.kt, LAW.mu, fn)
        assert after.tolist() == [fn * nx[0] + fs[0], fn * nx[1] + fs[1]]
        if setup == "run 0 post no":  # the cut stays: about half the cap of this overlap
            assert np.hypot(*fs) < 0.6 * LAW.mu * fn


@pytest.mark.lammps
def test_project_convention_differs_from_lammps_by_its_objective_slip():
    """The project convention is not LAMMPS's: on the path with rotations they differ by
    well above round-off, and on a superposed rotation by much more."""
    plain = path_a()
    project = run_path(plain, (RI, RJ), LAW, "project")
    assert 1e-4 < _worst(project, _lammps(plain), same_flags=False) < 0.05
    spun = spinning(plain)
    assert _worst(run_path(spun, (RI, RJ), LAW, "project"), _lammps(spun), False) > 0.1


# ------------------------------------------------------- the project convention


def _same_scalars(a, b, scale):
    for x, y in zip(a, b, strict=True):
        assert x["touching"] == y["touching"] and x["sliding"] == y["sliding"]
        for key in ("fn", "ft", "torque_i", "torque_j", "dissipation"):
            assert x[key] == pytest.approx(
                y[key], abs=1e-12 * scale * (RI if "torque" in key else 1)
            )
        assert x["history"] == pytest.approx(y["history"], abs=1e-12 * scale / LAW.kt)


@pytest.mark.parametrize("kind", ["constant", "spinning"])
def test_project_convention_is_objective(kind):
    """A rigid rotation of the path, constant or growing along it (theta += angle too),
    leaves fn, ft, history, sliding, torques and dissipation as they were and turns the
    force with it; LAMMPS's convention is objective only under the constant one."""
    plain = path_a()
    angles = [0.7] * len(plain) if kind == "constant" else [0.1 * k for k in range(len(plain))]
    turned = rotated(plain, angles)
    a = run_path(plain, (RI, RJ), LAW, "project")
    b = run_path(turned, (RI, RJ), LAW, "project")
    scale = max(ln["fn"] for ln in a)
    _same_scalars(a, b, scale)
    for x, y, angle in zip(a, b, angles[1:], strict=True):
        np.testing.assert_allclose(
            _rotation(angle) @ x["force_i"], y["force_i"], rtol=0, atol=1e-12 * scale
        )
    la = run_path(plain, (RI, RJ), LAW, "lammps")
    lb = run_path(turned, (RI, RJ), LAW, "lammps")
    gap = max(abs(x["ft"] - y["ft"]) for x, y in zip(la, lb, strict=True)) / scale
    assert gap < 1e-12 if kind == "constant" else gap > 0.05


@pytest.mark.parametrize("dtheta", [1e-3, -2e-2])
def test_rigid_rotation_of_a_touching_pair_slips_in_lammps_only(dtheta):
    """From zero history, a touching pair turned rigidly by dtheta: LAMMPS's slip is
    -eps dtheta (up to |l| dtheta^3 / 6, the chord), the project's is zero."""
    eps = 2e-5
    start = _state(0.3e-3, 0.1e-3, 0.2, 0.3e-3 + RI + RJ - eps, 0.1e-3, -0.1)
    states = [start] + rotated([start], [dtheta], centre=(1e-4, 2e-4))
    (lammps,) = run_path(states, (RI, RJ), LAW, "lammps")
    (project,) = run_path(states, (RI, RJ), LAW, "project")
    chord = (RI + RJ - eps) * abs(dtheta) ** 3 / 6
    assert abs(lammps["history"] + eps * dtheta) <= chord * 1.001 + 1e-12 * eps * abs(dtheta)
    assert abs(lammps["history"]) > 0.9 * eps * abs(dtheta)
    assert abs(project["history"]) <= 1e-9 * eps * abs(dtheta)


def _one_step(rng, h, turn=True):
    """A touching start and one random step of relative size ``h`` (rotations too where
    ``turn``); the step keeps the contact stuck."""
    start = _state(0.0, 0.0, 0.1, RI + RJ - 4e-5, 0.0, -0.3)
    dx = h * RI * rng.uniform(-1, 1, (2, 2))
    dth = h * rng.uniform(-1, 1, 2) if turn else np.zeros(2)
    return [start, PathState(start.x + dx, start.theta + dth)]


def test_conventions_differ_by_second_order_and_eps_times_the_rotation():
    """Over one step from the same (zero) history the two slips differ by
    |l_n| sin dphi - |l| dphi - (eps/2)(dth_i + dth_j) exactly: second order in the step
    plus O(eps/R) times the rotation; without rotations the difference falls as h^2."""
    rng = np.random.default_rng(23)
    for h in (2e-3, 5e-4, 1e-4):
        for _ in range(20):
            states = _one_step(rng, h)
            (lm,) = run_path(states, (RI, RJ), LAW, "lammps")
            (pr,) = run_path(states, (RI, RJ), LAW, "project")
            assert not lm["sliding"] and not pr["sliding"]
            ln, l = (s.x[1] - s.x[0] for s in states)
            dphi = np.arctan2(ln[0] * l[1] - ln[1] * l[0], ln @ l)
            eps = RI + RJ - np.hypot(*l)
            dth = states[1].theta - states[0].theta
            d = lm["history"] - pr["history"]
            exact = np.hypot(*ln) * np.sin(dphi) - np.hypot(*l) * dphi - eps / 2 * dth.sum()
            assert d == pytest.approx(exact, abs=1e-12 * abs(pr["history"]) + 1e-24)
            second = abs(np.hypot(*l) - np.hypot(*ln)) * abs(dphi)
            cubic = np.hypot(*ln) * abs(dphi) ** 3 / 6
            assert abs(d) <= second + cubic + eps / 2 * abs(dth.sum()) + 1e-12 * abs(d)
    ratios = []
    for seed in range(5):
        d = []
        for h in (1e-3, 5e-4):
            states = _one_step(np.random.default_rng(seed), h, turn=False)
            lm, pr = (run_path(states, (RI, RJ), LAW, c)[0]["history"] for c in CONVENTIONS)
            d.append(lm - pr)
        ratios.append(d[0] / d[1])
    assert np.allclose(ratios, 4.0, rtol=0.02)


@pytest.mark.parametrize("convention", CONVENTIONS)
def test_coulomb_limit_and_dissipation_along_the_path(convention):
    for states in (path_a(), spinning(path_a())):
        lines = run_path(states, (RI, RJ), LAW, convention)
        for line in lines:
            assert abs(line["ft"]) <= LAW.mu * line["fn"] * (1.0 + 1e-12)
            if line["sliding"]:
                assert abs(line["ft"]) == pytest.approx(LAW.mu * line["fn"], rel=1e-12)
        if convention == "project":
            assert all(line["dissipation"] >= 0.0 for line in lines)
            assert sum(line["dissipation"] for line in lines) > 0.0
            assert all(line["dissipation"] == 0.0 for line in lines if not line["sliding"])


# ----------------------------------------------------------------- the command line


def _csv(states) -> str:
    rows = [HEADER] + [
        ",".join(repr(float(v)) for v in (*s.x[0], s.theta[0], *s.x[1], s.theta[1])) for s in states
    ]
    return "\n".join(rows) + "\n"


LAW_ARGS = ["--radii", f"{RI!r},{RJ!r}", "--kn", "1e6", "--kt", "5e5", "--mu", "0.4"]


def test_cli_prints_the_numbers_of_run_path(tmp_path):
    states = path_a()[14:32]  # slip, creep, unload, reversal
    path = tmp_path / "path.csv"
    path.write_text(_csv(states))
    for convention in CONVENTIONS:
        r = subprocess.run(
            [sys.executable, "-m", "workflows.cli", "contact", "path", str(path), *LAW_ARGS,
             "--convention", convention],
            capture_output=True, text=True,
        )  # fmt: skip
        assert r.returncode == 0, r.stderr
        lines = [json.loads(t) for t in r.stdout.splitlines()]
        want = run_path(read_path(path.read_text()), (RI, RJ), LAW, convention)
        assert [ln.pop("state") for ln in lines] == list(range(1, len(states)))
        assert lines == want  # the same floats (JSON keeps every bit)
        assert any(ln["sliding"] for ln in lines) and not all(ln["sliding"] for ln in lines)


@pytest.mark.lammps
def test_cli_check_lammps_adds_lammps_and_fails_beyond_round_off(tmp_path, capsys, monkeypatch):
    path = tmp_path / "path.csv"
    path.write_text(_csv(path_a()[:24]))
    assert main(["contact", "path", str(path), *LAW_ARGS, "--convention", "lammps",
                 "--check-lammps"]) == 0  # fmt: skip
    lines = [json.loads(t) for t in capsys.readouterr().out.splitlines()]
    assert len(lines) == 23 and all(ln["deviation"]["force"] == 0.0 for ln in lines)
    assert all(ln["lammps"]["ft"] == ln["ft"] for ln in lines)
    assert main(["contact", "path", str(path), *LAW_ARGS, "--check-lammps"]) == 0  # project
    lines = [json.loads(t) for t in capsys.readouterr().out.splitlines()]
    assert max(ln["deviation"]["ft"] for ln in lines) > 1e-4
    import coupler.validation.contact_path as contact_path

    monkeypatch.setattr(contact_path, "ROUND_OFF", -1.0)  # any deviation is too much
    assert main(["contact", "path", str(path), *LAW_ARGS, "--convention", "lammps",
                 "--check-lammps"]) == 1  # fmt: skip
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("twoscale: failed: the LAMMPS convention")


GOOD = f"{HEADER}\n0,0,0,1.59e-3,0,0\n0,0,0,1.59e-3,1e-6,0\n"
BAD_FILES = {
    "wrong header": "xi,yi,xj,yj,thetai,thetaj\n0,0,0,1.59e-3,0,0\n0,0,0,1.59e-3,1e-6,0\n",
    "non-numeric": f"{HEADER}\n0,0,0,1.59e-3,0,0\n0,0,zero,1.59e-3,1e-6,0\n",
    "five values": f"{HEADER}\n0,0,0,1.59e-3,0,0\n0,0,0,1.59e-3,1e-6\n",
    "not finite": f"{HEADER}\n0,0,0,1.59e-3,0,0\n0,0,0,inf,1e-6,0\n",
    "one state only": f"{HEADER}\n0,0,0,1.59e-3,0,0\n",
    "empty": "",
    "coincident centres": f"{HEADER}\n0,0,0,1.59e-3,0,0\n1e-3,0,0,1e-3,0,0.1\n",
}
BAD_ARGS = {
    "radii zero": ["--radii", "0,6e-4"],
    "radii negative": ["--radii", "1e-3,-6e-4"],
    "radii one value": ["--radii", "1e-3"],
    "radii text": ["--radii", "1e-3,big"],
    "radii nan": ["--radii", "1e-3,nan"],
    "mu zero": ["--mu", "0"],
    "mu negative": ["--mu", "-0.1"],
    "mu too large": ["--mu", "1e3"],
    "mu text": ["--mu", "high"],
    "mu nan": ["--mu", "nan"],
    "kt zero": ["--kt", "0"],
    "kt far below kn": ["--kt", "1e-3"],
    "kt negative": ["--kt", "-5e5"],
    "kt inf": ["--kt", "inf"],
    "kn zero": ["--kn", "0"],
    "kn negative": ["--kn", "-1e6"],
    "kn text": ["--kn", "stiff"],
    "kn overflow": ["--kn", "1e309"],
}


def _args(**override):
    args = dict(zip(LAW_ARGS[::2], LAW_ARGS[1::2], strict=True))
    for flag, value in override.items():
        args[flag] = value
    return [x for kv in args.items() for x in kv]


def _one_line_error(capsys, argv):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse
        code = exc.code
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("twoscale: error: "), err
    return err


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_cli_bad_path_file_is_one_line_exit_2(tmp_path, capsys, case):
    path = tmp_path / "path.csv"
    path.write_text(BAD_FILES[case])
    err = _one_line_error(capsys, ["contact", "path", str(path), *LAW_ARGS])
    assert str(path) in err


@pytest.mark.parametrize("case", sorted(BAD_ARGS))
def test_cli_bad_law_or_radii_is_one_line_exit_2(tmp_path, capsys, case):
    path = tmp_path / "path.csv"
    path.write_text(GOOD)
    flag, value = BAD_ARGS[case]
    err = _one_line_error(capsys, ["contact", "path", str(path), *_args(**{flag: value})])
    assert flag.lstrip("-") in err


def test_cli_missing_file_and_folder_are_one_line_exit_2(tmp_path, capsys):
    _one_line_error(capsys, ["contact", "path", str(tmp_path / "none.csv"), *LAW_ARGS])
    _one_line_error(capsys, ["contact", "path", str(tmp_path), *LAW_ARGS])
    r = subprocess.run(
        [sys.executable, "-m", "workflows.cli", "contact", "path", str(tmp_path), *LAW_ARGS],
        capture_output=True, text=True,
    )  # fmt: skip
    assert r.returncode == 2 and r.stdout == "" and r.stderr.count("\n") == 1


# ---------------------------------------------------------------- rolling resistance

ROLLING = ContactLaw(kn=1e6, kt=5e5, mu=0.4, kr=2e5, mur=0.05)  # kr [N/m^2]
REFF = RI * RJ / (RI + RJ)


def test_rolling_law_renders_lammps_sds_and_validates():
    assert ROLLING.rolling == "sds" and ROLLING.history_size() == 2
    assert ROLLING.lammps_pair_coeff() == (
        "* * hooke 1000000.0 0.0 tangential linear_history 500000.0 0.0 0.4 "
        "rolling sds 200000.0 0.0 0.05 damping mass_velocity"
    )
    assert "rolling" not in LAW.lammps_pair_coeff() and LAW.rolling is None
    assert ROLLING.as_dict()["kr"] == 2e5 and "kr" not in LAW.as_dict()
    from coupler.errors import InputError

    for bad in (dict(kr=2e5), dict(mur=0.05), dict(kr=1e-3, mur=0.05), dict(kr=2e5, mur=-1),
                dict(kr=float("nan"), mur=0.1), dict(kr=2e5, mur=0.05, mu=0.0)):  # fmt: skip
        with pytest.raises(InputError):
            ContactLaw(kn=1e6, **{"kt": 5e5, "mu": 0.4, **bad})


@pytest.mark.lammps
def test_rolling_resistance_matches_lammps_to_round_off():
    """path_a with rolling resistance: the rolling spring sticks and slides (both discs
    turn), opens and starts again from zero; LAMMPS's torques bit for bit."""
    states = path_a()
    theirs = _lammps_law(states, ROLLING)
    rolls = [ln["rolling_sliding"] for ln in theirs if ln["touching"]]
    assert any(rolls) and not all(rolls)
    ours = run_path(states, (RI, RJ), ROLLING, "lammps")
    assert _worst(ours, theirs) <= LAMMPS_TOLERANCE
    assert [a["rolling_sliding"] for a in ours] == [b["rolling_sliding"] for b in theirs]
    for line in theirs:  # the rolling torque keeps its limit in LAMMPS itself
        assert abs(line["rolling_torque"]) <= ROLLING.mur * line["fn"] * REFF * (1 + 1e-12)
    # rolling is objective in both conventions: they agree on it to round-off
    project = run_path(states, (RI, RJ), ROLLING, "project")
    scale = max(ln["fn"] for ln in theirs) * REFF
    for a, b in zip(project, ours, strict=True):
        assert a["rolling_torque"] == pytest.approx(b["rolling_torque"], abs=1e-12 * scale)


@pytest.mark.lammps
def test_lammps_reverses_the_rolling_torque_where_its_neighbour_list_turns_the_pair():
    """A rolled contact turned rigidly by 2 pi: no relative rotation, so its rolling torque
    stays (both conventions).  LAMMPS 22 Jul 2025 negates the rolling history when its
    neighbour list stores the pair the other way round (the default history transfer,
    right for the tangential history, wrong for vrl, which does not change sign): its
    rolling torque flips sign over part of the turn.  Where this fails, LAMMPS has
    stopped doing so: update rolling.lammps_step's notes and docs/friction.md."""
    start = [_state(0, 0, 0, RI + RJ - 2e-5, 0, 0), _state(0, 0, 4e-3, RI + RJ - 2e-5, 0, -1e-3)]
    states = start + rotated([start[1]] * 36, [np.pi / 18 * k for k in range(1, 37)])
    ours = run_path(states, (RI, RJ), ROLLING, "lammps")
    theirs = _lammps_law(states, ROLLING)
    torque = ours[0]["rolling_torque"]
    assert torque != 0.0
    assert all(ln["rolling_torque"] == pytest.approx(torque, rel=1e-12) for ln in ours)
    signs = [np.sign(ln["rolling_torque"]) * np.sign(torque) for ln in theirs]
    for a, b in zip(ours, theirs, strict=True):
        assert abs(b["rolling_torque"]) == pytest.approx(abs(a["rolling_torque"]), rel=1e-12)
    assert signs[0] == 1 and -1 in signs


@pytest.mark.parametrize("convention", CONVENTIONS)
def test_rolling_limit_objectivity_and_dissipation(convention):
    plain = path_a()
    a = run_path(plain, (RI, RJ), ROLLING, convention)
    b = run_path(spinning(plain), (RI, RJ), ROLLING, convention)
    scale = max(ln["fn"] for ln in a) * REFF
    for x, y in zip(a, b, strict=True):
        assert abs(x["rolling_torque"]) <= ROLLING.mur * x["fn"] * REFF * (1 + 1e-12)
        assert x["rolling_torque"] == pytest.approx(y["rolling_torque"], abs=1e-12 * scale)
        assert x["rolling_sliding"] == y["rolling_sliding"]
    if convention == "project":
        plain_friction = run_path(plain, (RI, RJ), LAW, "project")
        pairs = list(zip(a, plain_friction, strict=True))
        assert all(x["dissipation"] >= y["dissipation"] >= 0.0 for x, y in pairs)
        assert sum(x["dissipation"] - y["dissipation"] for x, y in pairs) > 0.0  # rolling


def test_cli_rolling_prints_the_numbers_of_run_path(tmp_path, capsys):
    path = tmp_path / "path.csv"
    path.write_text(_csv(path_a()[10:30]))
    assert main(["contact", "path", str(path), *LAW_ARGS, "--rolling", "2e5,0.05"]) == 0
    lines = [json.loads(t) for t in capsys.readouterr().out.splitlines()]
    for line in lines:
        line.pop("state")
    assert lines == run_path(read_path(path.read_text()), (RI, RJ), ROLLING, "project")


@pytest.mark.parametrize("value", ["2e5", "0,0.05", "2e5,0", "1e-3,0.05", "2e5,500", "a,b"])
def test_cli_bad_rolling_is_one_line_exit_2(tmp_path, capsys, value):
    path = tmp_path / "path.csv"
    path.write_text(GOOD)
    err = _one_line_error(capsys, ["contact", "path", str(path), *LAW_ARGS, "--rolling", value])
    assert "--rolling" in err
