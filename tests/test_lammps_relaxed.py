"""The relaxed RVE in LAMMPS (coupler.micro.relaxed.lammps_minimiser) against the native relaxed RVE
and
docs/theory.md §7: the same minimum from the same start, A_rel = central differences of relaxed
P, purity in (F, w_n), objectivity, the engine interface and its state objects."""

import json

import numpy as np
import pytest
from compare import rel

from coupler.errors import InadmissibleState
from coupler.micro import make_engine
from coupler.micro.relaxed import lammps_minimiser as LR
from coupler.micro.relaxed import model as rk
from coupler.micro.relaxed import native as R
from coupler.micro.relaxed.lammps import RelaxedLammpsEngine
from coupler.rve import example_rve_path, load_rve
from coupler.tensors import rotate_first_piola, rotate_tangent

pytestmark = pytest.mark.lammps

SHEAR = np.array([[0.3, 1.0], [0.0, -0.2]])


def rotation(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


@pytest.fixture(scope="module")
def lmp(rve):
    with LR.LammpsRelaxer(rve) as relaxer:
        yield relaxer


@pytest.fixture(scope="module")
def start(rve):
    """The example RVE relaxed natively at F = I from its file positions (the shared start)."""
    return R.evaluate(rve, np.eye(2), R.initial_state(rve))


def _directions(k, seed=5):
    D = np.random.default_rng(seed).standard_normal((k, 2, 2))
    return D / np.linalg.norm(D, axis=(1, 2))[:, None, None]


@pytest.mark.parametrize("strain", [1e-5, 1e-4, 1e-3, 1e-2])
def test_native_and_lammps_reach_the_same_minimum_from_the_same_start(rve, lmp, start, strain):
    for D in [SHEAR / np.linalg.norm(SHEAR), *_directions(2)]:
        F = np.eye(2) + strain * D
        a = R.evaluate(rve, F, start.state)
        b = LR.evaluate(lmp, F, start.state)
        x = b.relaxation
        assert x.residual * x.force_scale <= max(
            LR.RESIDUAL_TOLERANCE * x.force_scale, LR.roundoff_floor(lmp, F)
        )
        assert rel(b.first_piola, a.first_piola) <= 1e-8
        assert rel(b.tangent, a.tangent) <= 1e-6
        assert abs(b.energy - a.energy) <= 1e-8 * a.energy
        live = ~a.state["rattler"]
        assert np.array_equal(a.state["rattler"], b.state["rattler"])
        w = a.state["fluctuation"]
        assert np.max(np.abs(b.state["fluctuation"][live] - w[live])) <= 1e-8 * np.abs(w).max()


def test_lammps_relaxation_from_the_file_positions_matches_the_native_start(rve, lmp, start):
    b = LR.evaluate(lmp, np.eye(2), R.initial_state(rve))
    assert rel(b.first_piola, start.first_piola) <= 1e-8
    assert rel(b.tangent, start.tangent) <= 1e-6


def test_lammps_relaxed_tangent_matches_central_differences_of_relaxed_stress(rve, lmp, start):
    F = np.eye(2) + 2e-3 * SHEAR
    base = LR.evaluate(lmp, F, start.state)
    h = 1e-7
    fd = np.zeros_like(base.tangent)
    for k in range(2):
        for L in range(2):
            dF = np.zeros((2, 2))
            dF[k, L] = h
            Pp = LR.evaluate(lmp, F + dF, base.state, tangent=False).first_piola
            Pm = LR.evaluate(lmp, F - dF, base.state, tangent=False).first_piola
            fd[:, :, k, L] = (Pp - Pm) / (2 * h)
    assert rel(base.tangent, fd) <= 1e-6
    # A_w - A_rel is positive semidefinite (the condensation only softens)
    D = (base.tangent_fixed_w - base.tangent).reshape(4, 4)
    assert np.linalg.eigvalsh(0.5 * (D + D.T)).min() >= -1e-9 * np.abs(D).max()


def test_lammps_relaxed_evaluation_is_pure_in_F_and_the_committed_state(rve, lmp, start):
    F = np.eye(2) + 3e-3 * SHEAR
    w_before = start.state["fluctuation"].tobytes()
    a = LR.evaluate(lmp, F, start.state)
    LR.evaluate(lmp, np.eye(2) - 8e-3 * SHEAR, start.state)  # other history in the instance
    b = LR.evaluate(lmp, F, start.state)
    with LR.LammpsRelaxer(rve) as fresh:
        c = LR.evaluate(fresh, F, start.state)
    assert start.state["fluctuation"].tobytes() == w_before
    for x in (b, c):
        assert x.energy == a.energy
        assert x.first_piola.tobytes() == a.first_piola.tobytes()
        assert x.tangent.tobytes() == a.tangent.tobytes()
        assert x.state.identical(a.state)


def test_lammps_relaxed_response_is_objective(rve, lmp, start):
    F = np.eye(2) + 3e-3 * SHEAR
    Q = rotation(0.7)
    a = LR.evaluate(lmp, F, start.state)
    rotated = start.state.replace(fluctuation=start.state["fluctuation"] @ Q.T)
    b = LR.evaluate(lmp, Q @ F, rotated)
    assert rel(b.first_piola, rotate_first_piola(Q, a.first_piola)) <= 1e-9
    assert rel(b.tangent, rotate_tangent(Q, a.tangent)) <= 1e-8
    assert abs(b.energy - a.energy) <= 1e-10 * a.energy


def test_engine_commits_per_gauss_point_with_the_native_state_objects(rve, start):
    with make_engine("lammps", rve, kinematics="relaxed") as eng:
        assert isinstance(eng, RelaxedLammpsEngine) and eng.kinematics == "relaxed"
        F = np.stack([np.eye(2) + 1e-3 * SHEAR, np.eye(2) - 1e-3 * SHEAR])
        r1 = eng.evaluate(F)
        again = eng.evaluate(F)  # trials start from the committed state: same answer
        assert r1.first_piola.tobytes() == again.first_piola.tobytes()
        assert eng.commit() == 2
        committed = eng.store.committed(1)
        # the LAMMPS engine's committed state drives the native evaluation, and back
        nat = R.evaluate(rve, F[1], committed)
        assert rel(nat.first_piola, r1.first_piola[1]) <= 1e-8
        assert rel(eng.evaluate(F).first_piola[1], nat.first_piola) <= 1e-8
        cs = eng.contacts(np.eye(2))
        assert len(cs) == eng.start.contacts
        want = -rve.kn * cs.overlap[:, None] * cs.normal
        assert np.array_equal(cs.force, want) or rel(cs.force, want) <= 1e-14


def test_rve_eval_lammps_relaxed_prints_the_lammps_relaxed_response(capsys, rve):
    from workflows.cli import main

    F = np.eye(2) + 1e-3 * SHEAR
    arg = "--F=" + ",".join(repr(v) for v in F.ravel().tolist())
    path = str(example_rve_path())
    assert main(["rve", "eval", path, arg, "--engine", "lammps", "--kinematics", "relaxed"]) == 0
    out = json.loads(capsys.readouterr().out)
    with LR.LammpsRelaxer(rve) as fresh:
        start = LR.evaluate(fresh, np.eye(2), R.initial_state(rve), tangent=False)
        want = LR.evaluate(fresh, F, start.state)
    assert out["engine"] == "lammps" and out["kinematics"] == "relaxed"
    assert np.array_equal(np.array(out["P"]), want.first_piola)
    assert np.array_equal(np.array(out["A"]), want.tangent)
    assert out["relaxation"]["iterations"] == want.iterations
    assert out["relaxation"]["start_iterations"] == start.iterations


@pytest.mark.parametrize("strain", [1e-5, 1e-4])
def test_default_rve_with_rattlers_relaxes_to_the_native_minimum_at_lammps_round_off(strain):
    # 700 discs, 79 rattlers: LAMMPS's forces (absolute coordinates) stall at ~2e-11 of
    # kn*mean(eps), above 1e-12; the stall below the round-off floor counts as converged
    from coupler.rve import default_rve_path

    rve = load_rve(default_rve_path())
    start = R.evaluate(rve, np.eye(2), R.initial_state(rve), tangent=False)
    F = np.eye(2) + strain * SHEAR
    a = R.evaluate(rve, F, start.state)
    with LR.LammpsRelaxer(rve) as lmp:
        b = LR.evaluate(lmp, F, start.state)
        floor = LR.roundoff_floor(lmp, F)
    assert b.relaxation.residual * b.relaxation.force_scale <= floor
    assert rel(b.first_piola, a.first_piola) <= 1e-8
    assert rel(b.tangent, a.tangent) <= 1e-6
    assert np.array_equal(a.state["rattler"], b.state["rattler"]) and a.rattlers > 0


def test_rve_crosscheck_relaxed_passes_on_the_example_rve(capsys):
    from workflows.cli import main

    assert (
        main(["rve", "crosscheck", str(example_rve_path()), "--kinematics", "relaxed", "--json"])
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert out["passed"] and out["kinematics"] == "relaxed"
    assert out["tolerance_P"] == 1e-8 and out["tolerance_A"] == 1e-6
    rows = out["rows"]
    assert len(rows) == 18 and all(r["same_network"] for r in rows)
    assert max(max(r["dev_P"], r["dev_W"]) for r in rows) <= 1e-8
    assert max(r["dev_A"] for r in rows) <= 1e-6
    assert any(r["fire_steps"][1] > 0 for r in rows)  # a rearranging increment is in it


def test_rve_crosscheck_relaxed_exits_1_outside_the_tolerance(capsys, monkeypatch):
    from coupler.validation import crosscheck_relaxed as C
    from workflows.cli import main

    monkeypatch.setattr(C, "battery", lambda d: [("shear", np.eye(d) + 1e-4 * SHEAR, np.eye(d))])
    path = str(example_rve_path())
    assert main(["rve", "crosscheck", path, "--kinematics", "relaxed", "--tolerance", "1e-30"]) == 1
    text = capsys.readouterr().out
    assert "FAILED (relaxed; tolerances P 1e-30, A 1e-30)" in text and "shear" in text


def test_crosscheck_rows_report_another_minimum_only_after_a_rearrangement():
    from coupler.validation.crosscheck_relaxed import RelaxedRow, deviation

    def row(same, fire):
        return RelaxedRow(
            "r", np.eye(2), 0.0, 0.1, 0.1, (10, 11), (0, 0), same, (3, 3), fire, (1e-13, 1e-13)
        )

    assert row(False, (0, 12)).other_minimum and row(False, (0, 12)).passed()
    assert not row(False, (0, 0)).other_minimum and not row(False, (0, 0)).passed()
    assert not row(True, (0, 12)).passed()  # same network: compared, 0.1 is outside
    # an unjammed packing: both at round-off of the start's scale count as equal
    assert deviation(np.array([1e-30]), np.array([0.0]), np.array([1.0])) == 0.0
    assert deviation(np.array([1e-3]), np.array([0.0]), np.array([1.0])) == 1.0


def test_contact_onset_stall_falls_back_to_fire_down_to_the_round_off_floor(
    rve, lmp, start, monkeypatch
):
    # the first line search pretends that neither E nor the residual decreases (contact
    # onset); FIRE then takes the residual to the floor and the minimum is the native one.
    # Without the committed contact set: no warm start, the usual path at once
    from coupler.micro.state.store import MicroState

    cold = MicroState(fluctuation=start.state["fluctuation"], rattler=start.state["rattler"])
    F = np.eye(2) + 1e-3 * SHEAR
    want = R.evaluate(rve, F, cold)
    real = LR._Minimiser._line_search
    calls = []

    def stalled(self, m, p, shifted):
        calls.append(m.res)
        if len(calls) == 1:
            raise LR._RoundOff
        return real(self, m, p, shifted)

    monkeypatch.setattr(LR._Minimiser, "_line_search", stalled)
    got = LR.evaluate(lmp, F, cold)
    assert calls[0] > LR.roundoff_floor(lmp, F) and got.relaxation.fire_steps > 0
    assert rel(got.first_piola, want.first_piola) <= 1e-8
    assert rel(got.tangent, want.tangent) <= 1e-6
    # a stall that FIRE does not resolve (here: one FIRE step) is a one-line InadmissibleState
    from coupler.errors import InadmissibleState

    def always(self, m, p, shifted):
        raise LR._RoundOff

    monkeypatch.setattr(LR._Minimiser, "_line_search", always)
    monkeypatch.setattr(LR, "MAX_FIRE_STEPS", 1)
    with pytest.raises(InadmissibleState, match="LAMMPS relaxation stalled at force residual"):
        LR.evaluate(lmp, np.eye(2) + 2e-3 * SHEAR, cold)


def test_three_dimensional_lammps_relaxation_matches_the_native_one():
    from coupler.rve import RVE

    rng = np.random.default_rng(11)
    m, a = 2, 1.0  # FCC, 2x2x2 cubic cells, 32 spheres, radii perturbed (test_relaxed.py)
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    X = np.array([(b + np.array(c)) * a for c in np.ndindex(m, m, m) for b in basis])
    X = (X + 0.02 * rng.standard_normal(X.shape)) % (m * a)
    r = (0.3536 + 0.01) * (1.0 + 0.03 * rng.standard_normal(len(X)))
    rve = RVE(X, r, np.eye(3) * m * a, 1e5)
    start = R.evaluate(rve, np.eye(3), R.initial_state(rve))
    F = np.eye(3) + 1e-3 * np.array([[0.2, 1.0, 0.0], [0.0, -0.1, 0.3], [0.1, 0.0, 0.0]])
    a = R.evaluate(rve, F, start.state)
    with LR.LammpsRelaxer(rve) as lmp:
        b = LR.evaluate(lmp, F, start.state)
        b0 = LR.evaluate(lmp, np.eye(3), R.initial_state(rve))
    assert rel(b.first_piola, a.first_piola) <= 1e-8
    assert rel(b.tangent, a.tangent) <= 1e-6
    assert rel(b0.first_piola, start.first_piola) <= 1e-8
    assert b.relaxation.residual <= 1e-12  # a small cell: LAMMPS's round-off is below it


def test_warm_start_from_the_committed_contact_set_reaches_the_cold_minimum(rve, lmp, start):
    from coupler.micro.relaxed.newton import contact_keys
    from coupler.micro.state.store import MicroState

    F = np.eye(2) + 1e-4 * SHEAR
    warm = LR.evaluate(lmp, F, start.state)  # the native start carries its contact set
    cold = LR.evaluate(
        lmp, F, MicroState(fluctuation=start.state["fluctuation"], rattler=start.state["rattler"])
    )
    assert warm.relaxation.warm_start and warm.relaxation.warm_iterations > 0
    assert not cold.relaxation.warm_start and cold.relaxation.warm_iterations == 0
    assert rel(warm.first_piola, cold.first_piola) <= 1e-8
    assert rel(warm.tangent, cold.tangent) <= 1e-6
    # the trial state holds the contact set of its own minimum (canonical rows), not the
    # start's: the next warm start holds what this minimum touches
    keys = warm.state["contacts"]
    assert np.array_equal(keys, contact_keys(warm.relaxation.contacts))
    assert np.array_equal(np.lexsort(keys.T[::-1]), np.arange(len(keys)))


def test_biaxial_material_point_with_lammps_relaxed_rves_follows_the_native_path(rve):
    # the macro-side commits: each converged step commits the engine's trial states, and
    # the next step's Newton iterations relax from them, in both engines
    from coupler.macro.material_point import PointSettings, biaxial_path

    strains = np.linspace(0.0, 5e-3, 3)
    paths = {}
    for name in ("native", "lammps"):
        with make_engine(name, rve, kinematics="relaxed") as engine:
            P0 = engine.evaluate(np.eye(2), tangent=False).first_piola[0]
            confining = -0.5 * float(np.trace(P0))
            paths[name] = biaxial_path(engine, strains, confining, settings=PointSettings())
    a, b = paths["native"], paths["lammps"]
    assert a.failure is None and b.failure is None and len(a.F) == len(b.F) == 3
    assert rel(b.F, a.F) <= 1e-10
    assert rel(b.first_piola, a.first_piola) <= 1e-8
    assert np.array_equal(a.iterations, b.iterations)


def test_an_instance_too_small_for_the_neighbour_list_restarts_before_it_relaxes(rve, lmp, start):
    # the box's limits raise "neigh_modify one" and restart the instance; the relaxation
    # then runs on the fresh one (it used the discarded instance before: AttributeError)
    F = np.eye(2) + 1e-3 * SHEAR
    want = LR.evaluate(lmp, F, start.state)
    with LR.LammpsRelaxer(rve, neigh_one=10) as small:
        got = LR.evaluate(small, F, start.state)
        assert small.box.neigh_one > 10
    assert got.first_piola.tobytes() == want.first_piola.tobytes()
    assert got.tangent.tobytes() == want.tangent.tobytes()


@pytest.mark.slow
def test_dilating_increment_that_unjams_the_default_rve_converges_in_lammps():
    """benchmarks/bench_relaxed.py --engine lammps --rve default --increments 1e-2, direction
    2: the increment dilates the committed default RVE until it nearly unjams.  LAMMPS
    converged to E = 2e-21 J with overlaps up to 1.5e-15 m, where the one-sided K_ww has an
    eigenvalue of -3.8e-12 kn along which E rises (gaps close), and raised "at a saddle of E
    ... no step along its direction lowers E" (the native engine converges there).  Now a
    flat curvature sends it once to FIRE down to one contact force's round-off: unjammed,
    every particle a rattler, W = P = A = 0 as natively."""
    from coupler.rve import default_rve_path
    from workflows.benchsuite.relaxed import Relaxer, committed_state, directions

    relaxer = Relaxer("lammps", load_rve(default_rve_path()))
    try:
        Fn, state = committed_state(relaxer)
        committed = relaxer.evaluate(Fn, state, False)
        res = relaxer.evaluate(Fn + 1e-2 * directions(4)[2], state)
    finally:
        relaxer.close()
    assert res.energy <= 1e-12 * committed.energy
    assert res.rattlers == 700
    assert np.all(np.isfinite(res.tangent)) and not np.any(res.tangent)
    assert np.abs(res.first_piola).max() <= 1e-9 * np.abs(committed.first_piola).max()


class _RunCount:
    """Counts LAMMPS runs (``LammpsRelaxer.at``) inside and outside line-search trials."""

    def __init__(self, monkeypatch):
        from coupler.micro.relaxed import lammps_instance as lammps_relaxer

        self.trials = self.other = self.reads = 0
        self._in_search = False
        at, backtrack = lammps_relaxer.LammpsRelaxer.at, LR._Minimiser._backtrack
        listed = lammps_relaxer.LammpsRelaxer._listed

        def counted_listed(relaxer, *a, **k):
            self.reads += 1
            return listed(relaxer, *a, **k)

        def counted_at(relaxer, *a, **k):
            if self._in_search:
                self.trials += 1
            else:
                self.other += 1
            return at(relaxer, *a, **k)

        def counted_backtrack(minimiser, *a, **k):
            self._in_search = True
            try:
                return backtrack(minimiser, *a, **k)
            finally:
                self._in_search = False

        monkeypatch.setattr(lammps_relaxer.LammpsRelaxer, "at", counted_at)
        monkeypatch.setattr(LR._Minimiser, "_backtrack", counted_backtrack)
        monkeypatch.setattr(lammps_relaxer.LammpsRelaxer, "_listed", counted_listed)

    def reset(self):
        self.trials = self.other = self.reads = 0


@pytest.mark.parametrize("strain", [1e-5, 1e-4, 1e-3])
def test_warm_start_runs_lammps_only_for_line_search_trials_and_follows_the_native_path(
    rve, lmp, start, strain, monkeypatch
):
    # the true model at the end of a held solve and the held model of a new set are read
    # from the run of the held iterate (LammpsRelaxer.again): besides the line-search
    # trials, one run at the start and one at the centred minimum (there were 5-6: two
    # more per held set).  Each held set is solved to WARM_REDUCTION of its starting
    # residual as natively: at 1e-3 the first held set met WARM_LOOSE at once, the next
    # set dropped the opened contacts without a step, and the warm start left after 16
    # iterations (22 in all, native 4)
    count = _RunCount(monkeypatch)
    for D in [SHEAR / np.linalg.norm(SHEAR), np.array([[1.0, 0.0], [0.0, 0.0]])]:
        F = np.eye(2) + strain * D
        a = R.evaluate(rve, F, start.state)
        count.reset()
        b = LR.evaluate(lmp, F, start.state)
        x = b.relaxation
        assert x.warm_start and x.fire_steps == 0
        assert count.other == 2
        assert count.trials >= x.iterations
        # one pass over LAMMPS's list per run (the held one finds the true contacts too,
        # the start's the committed set's held model and the true one)
        assert count.reads == count.trials + count.other
        # native's path up to the round-off floor of LAMMPS's forces, where LAMMPS stops
        # (as natively at its own floor) one iteration earlier at most
        assert a.relaxation.iterations - 1 <= x.iterations <= a.relaxation.iterations
        assert rel(b.first_piola, a.first_piola) <= 1e-8
        assert rel(b.tangent, a.tangent) <= 1e-6


def _assert_same_model(x, y):
    """Two models (true or held) with the same E, residual, g and contacts, bitwise."""
    assert x.E == y.E and x.res == y.res and np.array_equal(x.g, y.g)
    for name in ("i", "j", "image", "branch", "current_branch", "distance", "overlap"):
        assert np.array_equal(getattr(x.c, name), getattr(y.c, name))


def test_again_reads_bitwise_what_a_fresh_lammps_run_gives(rve, lmp, start):
    from coupler.micro.relaxed.newton import contact_keys

    F = np.eye(2) + 1e-3 * SHEAR
    fr = lmp.frame(F)
    lmp.enter(fr)
    try:
        w = np.asarray(start.state["fluctuation"]) @ fr.Q
        keys = np.asarray(start.state["contacts"])
        m = lmp.at(fr, w)
        runs = lmp.runs
        h = lmp.again(fr, m, keys)  # no run: LAMMPS's arrays are m's run's
        t = lmp.again(fr, h)
        own = lmp.held_of(t), lmp.again(fr, t, contact_keys(t.c))  # t's set held: no read
        assert lmp.runs == runs
        other = lmp.at(fr, w + 1e-9)  # another run: again() has to run again
        h2 = lmp.again(fr, m, keys)
        assert lmp.runs == runs + 2 and other.run != h2.run
        t2 = lmp.at(fr, w)
    finally:
        lmp.leave(fr)
    # some held contacts opened under F: the held set is not the true one
    assert len(h.c) == len(keys) and np.any(h.c.overlap < 0.0)
    assert np.array_equal(contact_keys(h.c), keys)
    for x, y in ((h, h2), (t, t2), (m, t2)):
        _assert_same_model(x, y)
    assert np.array_equal(t.pressure, t2.pressure)
    for x, y in ((own[0], own[1]), (h, h)):
        assert x.E == y.E and x.res == y.res
        # the compiled held gradient: relaxed_kernels.gradient's sums, bitwise
        assert np.array_equal(x.g, rk.gradient(rve.kn, y.c, rve.n_particles))
        _assert_same_model(x, y)


def test_compiled_contact_read_equals_the_general_path(rve, lmp, start, monkeypatch):
    from coupler.micro.relaxed import lammps_instance as lammps_relaxer

    F = np.eye(2) + 1e-3 * SHEAR
    fr = lmp.frame(F)
    lmp.enter(fr)
    try:
        w = np.asarray(start.state["fluctuation"]) @ fr.Q
        keys = np.asarray(start.state["contacts"])
        m = lmp.at(fr, w)
        fast = lmp.again(fr, m), lmp.again(fr, m, keys)
        missing = keys.copy()
        missing[0, 2:] = 7  # an image no list entry has
        with pytest.raises(lammps_relaxer._NotCovered):
            lmp.again(fr, m, missing)
        monkeypatch.setattr(lammps_relaxer.LammpsRelaxer, "_listed", lambda *a: None)
        slow = lmp.again(fr, m), lmp.again(fr, m, keys)
        with pytest.raises(lammps_relaxer._NotCovered):
            lmp.again(fr, m, missing)
    finally:
        lmp.leave(fr)
    for x, y in zip(fast, slow, strict=True):
        _assert_same_model(x, y)


@pytest.mark.slow
def test_bench_increments_of_the_default_rve_take_the_native_warm_path_in_lammps(monkeypatch):
    """benchmarks/bench_relaxed.py --increments 1e-4 from the committed state of the native
    engine (the same start for both): the warm start converges in LAMMPS in every
    direction, the fourth included (one indefinite held model), in native's iterations up
    to contacts at eps ~ 1e-19 m (a few ulps of r_i + r_j; LAMMPS's absolute coordinates do
    not resolve their sign, so a held set may differ by one), with two LAMMPS runs besides
    the line-search trials.  Before: 20 iterations in direction 0 (native 11), and five
    runs more per held set."""
    from coupler.rve import default_rve_path
    from workflows.benchsuite.relaxed import Relaxer, committed_state, directions

    rve = load_rve(default_rve_path())
    native = Relaxer("native", rve)
    Fn, state = committed_state(native)
    count = _RunCount(monkeypatch)
    with LR.LammpsRelaxer(rve) as lmp:
        for D in directions(4):
            F = Fn + 1e-4 * D
            a = native.evaluate(F, state)
            count.reset()
            b = LR.evaluate(lmp, F, state)
            x, y = b.relaxation, a.relaxation
            assert x.warm_start and y.warm_start and x.fire_steps == 0
            assert abs(x.iterations - y.iterations) <= 2
            assert count.other == 2
            assert rel(b.first_piola, a.first_piola) <= 1e-8
            assert rel(b.tangent, a.tangent) <= 1e-6


def test_a_committed_contact_outside_the_list_starts_cold_as_without_a_contact_set(rve, lmp, start):
    # the start reads the committed set's held model in the same pass as the true model;
    # a row no list entry has ends the warm start there, and the relaxation is the cold one
    from coupler.micro.state.store import MicroState

    keys = np.asarray(start.state["contacts"]).copy()
    keys[-1, 2:] = 7
    F = np.eye(2) + 1e-4 * SHEAR
    odd = LR.evaluate(lmp, F, start.state.replace(contacts=keys))
    cold = LR.evaluate(
        lmp, F, MicroState(fluctuation=start.state["fluctuation"], rattler=start.state["rattler"])
    )
    assert not odd.relaxation.warm_start and odd.relaxation.warm_iterations == 0
    assert odd.first_piola.tobytes() == cold.first_piola.tobytes()
    assert odd.tangent.tobytes() == cold.tangent.tobytes()
    assert odd.state["fluctuation"].tobytes() == cold.state["fluctuation"].tobytes()


def _battery_case(label):
    """A case of the stability battery (coupler/validation/extremes.py) on the example RVE: the
    case, its RVE and the RVE relaxed natively at F = I (the battery's start)."""
    from coupler.validation.extremes import micro_cases

    case = {c.label: c for c in micro_cases(load_rve(example_rve_path()), None)}[label]
    start = R.evaluate(case.rve, np.eye(2), R.initial_state(case.rve), tangent=False)
    return case, case.rve, start


def test_a_compressed_chain_saddle_is_left_as_natively():
    """The touching lattice under shear 1.3 (the stability battery's row): at w = 0 every
    disc is a link of a compressed chain, so a rattler by its contact count, but it carries
    force.  The strict-minimum check holds out only force-free particles, as natively: LAMMPS
    leaves the saddle and reaches the native minimum (W to 1e-12, w to round-off).  Holding
    the rattlers instead, it stopped at w = 0 with W = 51 790 Pa against 24 035 Pa."""
    case, rve, start = _battery_case("lattice, exactly touching, shear 1.3")
    native = R.evaluate(rve, case.F, start.state, tangent=False)
    with LR.LammpsRelaxer(rve) as lmp:
        got = LR.evaluate(lmp, case.F, start.state, tangent=False)
        # the minimum is not strict once the contacts at eps ~ 0 within LAMMPS's round-off
        # are left out, as natively: no tangent, in the same line (counting those contacts,
        # LAMMPS gave A_1212 = -6.3e6 Pa)
        with pytest.raises(InadmissibleState) as lammps_error:
            LR.evaluate(lmp, case.F, start.state, tangent=True)
    with pytest.raises(InadmissibleState) as native_error:
        R.evaluate(rve, case.F, start.state, tangent=True)
    assert str(lammps_error.value) == str(native_error.value)
    assert abs(got.energy - native.energy) <= 1e-12 * native.energy
    scale = float(np.abs(native.state["fluctuation"]).max())
    assert scale > 0.0  # w = 0 is the saddle
    assert np.abs(got.state["fluctuation"] - native.state["fluctuation"]).max() <= 1e-9 * scale


def test_f_beyond_the_relaxed_contact_search_is_refused_by_both_engines_alike():
    """The thin box diag(5e-4, 2) of the stability battery: the native relaxed list cannot
    be built (a limit of F alone), and the LAMMPS relaxed engine refuses the same F in the
    same line before it runs, where its own limits had taken it into a FIRE run that had not
    ended after 6 minutes."""
    case, rve, start = _battery_case("thin box diag(5e-4, 2) (thinner than the cutoff)")
    with pytest.raises(InadmissibleState) as native:
        R.evaluate(rve, case.F, start.state, tangent=False)
    with LR.LammpsRelaxer(rve) as lmp, pytest.raises(InadmissibleState) as lammps:
        LR.evaluate(lmp, case.F, start.state, tangent=False)
    assert str(lammps.value) == str(native.value)
    assert str(native.value).startswith("sigma_min(F) = 0.0004 is too extreme")


@pytest.mark.slow
def test_lost_atoms_in_lammps_fire_are_a_one_line_refusal_that_native_answers():
    """A disc 6 cells across: LAMMPS's FIRE carries a particle across the box in one step.
    Failed before the fix: the raw LAMMPS error "Lost atoms: original 70 current 6" (exit 1);
    now an InadmissibleState in one line, and the native relaxed engine answers the F."""
    from coupler.rve import RVE

    base = load_rve(example_rve_path())
    radii = base.radii.copy()
    radii[0] = 6.0 * base.cell[0, 0]
    rve = RVE(base.positions, radii, base.cell, base.kn)
    F = np.diag([0.8, 1.2])
    with make_engine("lammps", rve, kinematics="relaxed") as lammps:
        with pytest.raises(InadmissibleState, match="Lost atoms") as info:
            lammps.evaluate(F, tangent=False)
    assert "\n" not in str(info.value) and "native relaxed engine" in str(info.value)
    with make_engine("native", rve, kinematics="relaxed") as native:
        res = native.evaluate(F, tangent=False)
    assert res.contacts[0] > 0 and np.all(np.isfinite(res.first_piola))
