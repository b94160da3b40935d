"""The micro stability battery (issue 9, docs/extremes.md): both engines at extreme F.

Every case is answered finite, objective, with A = central differences of P and
the engines agreeing (beyond the LAMMPS round-off bound), or refused by both
engines with one line naming the limit.  Exceptions, each for a stated reason:
exactly touching and barely overlapping lattices, where P is not
differentiable (contacts open and close within the difference step) and
objectivity holds to round-off of the force scale only.
"""

import numpy as np
import pytest

from coupler.rve import example_rve_path, load_rve
from coupler.validation.extremes import micro_cases, run_case


# the affine rows run both engines: LAMMPS, slow; the relaxed rows below are native and fast
def affine(test):
    return pytest.mark.lammps(pytest.mark.slow(test))


CASES = {c.label: c for c in micro_cases(load_rve(example_rve_path()))}
NOT_DIFFERENTIABLE = [label for label in CASES if label.startswith("lattice")]
REFUSED = ["J = 1e-06"] + [label for label in CASES if label.startswith("stretch diag")]
# beyond double precision: F itself refused by both engines, before any search (issue 27)
BEYOND_PRECISION = {"1e308 I": "too large", "shear gamma = 1e18": "ill-conditioned"}
# the central-difference step 1e-7 |F| is 4e-4 of the thin stretch: contacts open and close
# within it, so A vs FD is about 1e-4 for both engines alike (docs/extremes.md)
THIN = [label for label in CASES if label.startswith("thin box")]
ANSWERED = [
    label
    for label in CASES
    if label not in NOT_DIFFERENTIABLE + REFUSED + THIN + list(BEYOND_PRECISION)
]


@affine
@pytest.mark.parametrize("label", ANSWERED)
def test_extreme_case_is_answered_finite_objective_with_a_consistent_tangent(label):
    row = run_case(CASES[label])
    for engine in (row.native, row.lammps):
        assert engine.refusal is None
        assert engine.finite
        assert engine.objectivity <= 1e-12
        assert engine.tangent_fd <= 1e-6
    assert row.native.contacts == row.lammps.contacts
    assert row.agreement <= 1e-10
    if label.startswith("tension"):
        assert row.native.contacts == 0
    else:
        assert row.native.contacts > 0


@affine
@pytest.mark.parametrize("label", THIN)
def test_box_thinner_than_the_cutoff_is_answered_by_both_engines_alike(label):
    """Failed before the fix: LAMMPS said "Cannot use neighbor bins - box size << cutoff"."""
    row = run_case(CASES[label])
    for engine in (row.native, row.lammps):
        assert engine.refusal is None and engine.finite
        assert engine.objectivity <= 1e-12
    assert row.native.contacts == row.lammps.contacts > 0
    assert row.agreement <= 1e-10
    assert abs(row.native.tangent_fd - row.lammps.tangent_fd) <= 1e-6


@affine
@pytest.mark.parametrize("label", REFUSED)
def test_extreme_case_is_refused_by_both_engines_in_one_line_naming_the_limit(label):
    row = run_case(CASES[label])
    for engine in (row.native, row.lammps):
        assert engine.refusal and "\n" not in engine.refusal
        assert "too extreme" in engine.refusal and "limit" in engine.refusal


@affine
@pytest.mark.parametrize("label", BEYOND_PRECISION)
def test_F_beyond_double_precision_is_refused_by_both_engines_in_one_line(label):
    """Failed before the fix: 1e308 I ended in a cKDTree overflow natively, the shear by 1e18
    in a Singular-matrix traceback in LAMMPS (natively: 7 contacts of round-off)."""
    row = run_case(CASES[label])
    for engine in (row.native, row.lammps):
        assert engine.refusal and "\n" not in engine.refusal
        assert engine.refusal.startswith("F[0] is too ") and "limit" in engine.refusal
        assert BEYOND_PRECISION[label] in engine.refusal


@affine
@pytest.mark.parametrize("label", NOT_DIFFERENTIABLE)
def test_touching_lattice_engines_agree_where_the_response_has_a_kink(label):
    row = run_case(CASES[label])
    assert row.native.finite and row.lammps.finite
    assert row.native.contacts == row.lammps.contacts > 0
    assert row.agreement <= 1e-10


@affine
def test_p_is_proportional_to_kn():
    from coupler.micro import make_engine

    rows = {}
    for label in ("kn = 0.001 at 0.9 I", "kn = 1e+12 at 0.9 I"):
        case = CASES[label]
        with make_engine("native", case.rve) as e:
            rows[label] = e.evaluate(case.F).first_piola[0] / case.rve.kn
    a, b = rows.values()
    assert np.max(np.abs(a - b)) <= 1e-14 * np.max(np.abs(a))


# --- relaxed kinematics (coupler/validation/extremes_relaxed.py): native, no LAMMPS ---

RELAXED_FAST = [
    "rotation 180 deg x 0.9 I",
    "cell smaller than a particle, 0.95 I",
    "tension 1.5 I (opens every contact)",
]


@pytest.fixture(scope="module")
def relaxed_battery():
    from coupler.validation.extremes_relaxed import RelaxedBattery

    return RelaxedBattery()


@pytest.mark.parametrize("label", RELAXED_FAST)
def test_relaxed_extreme_case_converges_objective_with_a_consistent_tangent(label, relaxed_battery):
    row = relaxed_battery(CASES[label])
    assert row.refusal is None and row.path == "direct"
    assert row.finite
    assert row.residual <= 1e-12
    assert row.objectivity <= 1e-12
    assert row.tangent_fd <= 1e-6 and row.tangent_fd_branch <= 1e-6
    assert row.energy_ratio <= 1.0
    if label.startswith("tension"):
        assert row.contacts == 0 and row.energy_ratio == 0.0
    else:
        assert row.contacts > 0


def test_relaxed_p_is_proportional_to_kn():
    from coupler.micro.relaxed import native as relaxed

    got = []
    for label in ("kn = 0.001 at 0.9 I", "kn = 1e+12 at 0.9 I"):
        case = CASES[label]
        start = relaxed.evaluate(
            case.rve, np.eye(2), relaxed.initial_state(case.rve), tangent=False
        )
        res = relaxed.evaluate(case.rve, case.F, start.state, tangent=False)
        got.append(res.first_piola / case.rve.kn)
    a, b = got
    assert np.max(np.abs(a - b)) <= 1e-12 * np.max(np.abs(a))


def test_relaxed_failure_is_one_line_naming_the_reason(relaxed_battery, monkeypatch):
    """A relaxation that cannot converge is a row with a one-line reason, not an exception:
    with the Newton limit at 1 the direct jump and both paths fail, each named."""
    import functools

    from coupler.micro.relaxed import native as relaxed
    from coupler.micro.relaxed import newton as relaxed_newton
    from coupler.validation.extremes_relaxed import check_relaxed

    case = CASES["J = 0.3"]
    start = relaxed_battery.start(case.rve)
    monkeypatch.setattr(relaxed, "relax", functools.partial(relaxed_newton.relax, max_iterations=1))
    row = check_relaxed(case.rve, case.F, start)
    assert row.refusal and "\n" not in row.refusal
    assert row.refusal.startswith("direct: relaxation did not converge in 1 Newton iterations")
    assert "; path of 10: increment" in row.refusal and "; path of 50: increment" in row.refusal


def test_relaxed_path_ends_at_f_and_rotates_continuously():
    from coupler.validation.extremes import rotation
    from coupler.validation.extremes_relaxed import path_points, polar

    F = rotation(180.0) @ np.array([[1.0, 5.0], [0.0, 1.0]])
    pts = path_points(F, 10)
    assert len(pts) == 10 and np.array_equal(pts[-1], F)
    assert all(np.linalg.det(G) > 0 for G in pts)
    R, U = polar(F)
    assert np.allclose(R @ U, F) and np.allclose(U, U.T)
    assert np.all(np.linalg.eigvalsh(U) > 0)
    angles = [np.degrees(np.arctan2(polar(G)[0][1, 0], polar(G)[0][0, 0])) for G in pts[:-1]]
    assert np.all(np.diff(np.abs(angles)) > 0)


def test_relaxed_row_over_its_budget_tries_no_path(relaxed_battery, monkeypatch):
    import functools

    from coupler.micro.relaxed import native as relaxed
    from coupler.micro.relaxed import newton as relaxed_newton
    from coupler.validation import extremes_relaxed

    case = CASES["J = 0.3"]
    start = relaxed_battery.start(case.rve)
    monkeypatch.setattr(relaxed, "relax", functools.partial(relaxed_newton.relax, max_iterations=1))
    monkeypatch.setattr(extremes_relaxed, "ROW_BUDGET_S", 0.0)
    row = extremes_relaxed.check_relaxed(case.rve, case.F, start)
    assert row.refusal.endswith("; path of 10 not tried (row over 0 s)")


def test_relaxed_lattice_tangent_check_across_a_kink_says_so_in_one_line(relaxed_battery):
    """The barely overlapping lattice (overlap 1e-9 of r_i + r_j, far inside the difference
    step 1e-7): every contact sits within the step of eps = 0, so P is not differentiable
    and relaxations at F +- h meet flat saddles of compressed chains.  Failed before: the row
    failed as "tangent check at F +- h: relaxation: at a saddle ...", counted against the
    minimiser; now the relaxation at F and the objectivity check pass and the tangent cells
    say "not differentiable" in one line."""
    case = CASES["lattice, overlap 1e-09 of r_i + r_j"]
    row = relaxed_battery(case)
    assert row.refusal is None and row.path == "direct"
    assert row.contacts == 48 and row.finite
    assert row.residual <= 1e-12 and row.objectivity <= 1e-6
    assert row.kink_pairs == 48
    for note in (row.tangent_note, row.branch_note):
        assert note.startswith("not differentiable: 48 pairs within the step of eps = 0")
        assert "\n" not in note
    assert np.isnan(row.tangent_fd) and np.isnan(row.tangent_fd_branch)


def test_relaxed_tangent_check_failure_without_a_kink_fails_the_row(relaxed_battery, monkeypatch):
    """Away from a kink a relaxation that fails at F +- h still fails the row, named."""
    from coupler.errors import InadmissibleState
    from coupler.micro.relaxed import native as relaxed
    from coupler.validation.extremes_relaxed import check_relaxed, kink_pairs

    case = CASES["cell smaller than a particle, 0.95 I"]
    start = relaxed_battery.start(case.rve)
    at_F = relaxed.evaluate(case.rve, case.F, start.state)
    assert kink_pairs(case.rve, case.F, at_F.state, 1e-7) == 0
    evaluate = relaxed.evaluate

    def failing_off_F(rve, F, state, tangent=True):
        if not np.allclose(F @ F.T, case.F @ case.F.T, rtol=0, atol=1e-12):
            raise InadmissibleState("relaxation: made to fail")
        return evaluate(rve, F, state, tangent=tangent)

    monkeypatch.setattr(relaxed, "evaluate", failing_off_F)
    row = check_relaxed(case.rve, case.F, start)
    assert row.refusal == "tangent check at F +- h: relaxation: made to fail"


def test_relaxed_f_refused_by_the_contact_search_tries_no_path(relaxed_battery):
    """J = 1e-6: the relaxed neighbour list refuses F itself (a limit of F alone), so the
    paths, which end at that F, are not tried.  Before: both paths ran (108 s under load)
    to be refused at their last increment."""
    row = relaxed_battery(CASES["J = 1e-06"])
    assert row.refusal and "\n" not in row.refusal
    assert row.refusal.startswith("direct: sigma_min(F) = ")
    assert "too extreme" in row.refusal and "limit" in row.refusal
    assert row.refusal.endswith("(F itself is refused: no path tried)")
    assert "path of" not in row.refusal


@pytest.mark.parametrize("label", ["stretch diag(1e-20, 1e+20) (det F = 1)", *BEYOND_PRECISION])
def test_relaxed_f_beyond_the_engines_limits_tries_no_path(relaxed_battery, label):
    """F itself beyond a limit of F alone (the contact search, double precision): refused at
    once in one line, no path tried (a path's increments before F reach it at the last)."""
    row = relaxed_battery(CASES[label])
    assert row.refusal and "\n" not in row.refusal and "limit" in row.refusal
    assert row.refusal.endswith("(F itself is refused: no path tried)")
    assert "path of" not in row.refusal and row.seconds < 10.0


def test_relaxed_tangent_of_compressed_chains_matches_central_differences(relaxed_battery):
    """Elongated diag(10, 0.1): every disc is a link of a compressed chain (two contacts,
    counted as a rattler and held), the chains carry P_22.  Failed before: their contacts
    were left out of the tangent with the rattlers', A_rel = 0 (A vs FD 1.0)."""
    row = relaxed_battery(CASES["elongated diag(10, 0.1)"])
    assert row.refusal is None and row.finite
    assert row.contacts == 70 and row.rattlers == 70
    assert row.tangent_fd <= 1e-6 and row.tangent_fd_branch <= 1e-6


# --- the LAMMPS relaxed engine in the relaxed battery (coupler/micro/extremes_relaxed_lammps) ---

LAMMPS_RELAXED_FAST = [
    "rotation 180 deg x 0.9 I",
    "cell smaller than a particle, 0.95 I",
    "tension 1.5 I (opens every contact)",
]


@pytest.fixture(scope="module")
def lammps_battery():
    from coupler.validation.extremes_relaxed import RelaxedBattery

    battery = RelaxedBattery(lammps=True)
    yield battery
    battery.close()


@pytest.mark.lammps
@pytest.mark.parametrize("label", LAMMPS_RELAXED_FAST)
def test_lammps_relaxed_row_converges_and_agrees_with_native_from_the_same_start(
    label, lammps_battery
):
    """The LAMMPS relaxation at F from the native row's start converges to the same minimum
    (same load-bearing network and rattlers), P within 1e-8 and A_rel within 1e-6 of the
    native relaxation (issue 12), and is objective."""
    from coupler.validation.crosscheck_relaxed import TOLERANCE_A, TOLERANCE_P
    from coupler.validation.extremes_relaxed_lammps import lammps_cells

    row = lammps_battery(CASES[label])
    assert row.refusal is None
    lmp = row.lammps
    assert lmp.failure is None and lmp.skipped is None
    assert lmp.native and lmp.same_network
    assert lmp.dev_P <= TOLERANCE_P and lmp.dev_A <= TOLERANCE_A
    assert lmp.agrees and not lmp.other_minimum
    assert lmp.residual <= 1e-12
    assert lmp.contacts == row.contacts and lmp.rattlers == row.rattlers
    assert lmp.objectivity <= 1e-12
    cells = lammps_cells(lmp)
    assert cells[0].startswith(f"converged: {lmp.iterations} + {lmp.fire_steps}, ")
    assert "**" not in cells[1]


@pytest.mark.lammps
def test_lammps_relaxed_rearranging_row_agrees_or_names_another_minimum(lammps_battery):
    """Shear gamma = 5 from the F = I state rearranges the packing (FIRE in both engines):
    the two may land in different minima (on main at this test's writing: LAMMPS in one of
    0.88 of the native energy, 147 against 156 load-bearing contacts).  Either the same
    minimum within the tolerances, or another minimum that the row names, which the native
    engine, relaxed from LAMMPS's minimum, confirms: it stays there, P within 1e-8 and A
    within 1e-6 of LAMMPS."""
    from coupler.validation.crosscheck_relaxed import TOLERANCE_A, TOLERANCE_P
    from coupler.validation.extremes_relaxed_lammps import lammps_cells

    row = lammps_battery(CASES["shear gamma = 5"])
    assert row.refusal is None
    lmp = row.lammps
    assert lmp.failure is None and lmp.native and lmp.fire
    if lmp.same_network:
        assert lmp.agrees
    else:
        assert lmp.other_minimum
        assert lmp.confirmed is not None, lmp.confirm_note
        assert lmp.confirmed[0] <= TOLERANCE_P and lmp.confirmed[1] <= TOLERANCE_A
        assert lammps_cells(lmp)[1].startswith("another minimum (rearranged)")
        assert "**" not in lammps_cells(lmp)[1]


@pytest.mark.lammps
def test_lammps_relaxed_state_without_a_native_answer_is_checked_natively(lammps_battery):
    """The touching lattice under shear 1.3: the native relaxation has no answer (its minimum
    has no tangent).  LAMMPS's state is handed to the native engine: the row either fails in
    one line, or says whether the native engine stays there.  Before 68eccd8 LAMMPS stopped at
    w = 0 (every disc a link of a compressed chain, so a rattler) and the native engine left
    it for a state of 0.46 of its energy; since, LAMMPS fails there in one line, as native
    (docs/extremes.md)."""
    from coupler.validation.extremes_relaxed_lammps import lammps_cells

    row = lammps_battery(CASES["lattice, exactly touching, shear 1.3"])
    assert row.refusal
    lmp = row.lammps
    assert not lmp.native
    if lmp.failure is not None:
        assert "\n" not in lmp.failure
    elif lmp.confirmed is None:
        assert lmp.confirm_note.startswith("native from LAMMPS's state")
        assert lammps_cells(lmp)[1] == f"no native answer; **{lmp.confirm_note}**"


@pytest.mark.lammps
def test_lammps_relaxed_refuses_f_beyond_its_limits_in_one_line(lammps_battery):
    """J = 1e-6: refused by the native contact search and by LAMMPS's limits of F alone
    (neighbour pairs and ghost atoms), each in one line."""
    from coupler.validation.extremes_relaxed_lammps import lammps_cells

    row = lammps_battery(CASES["J = 1e-06"])
    assert row.refusal and row.refusal.endswith("(F itself is refused: no path tried)")
    lmp = row.lammps
    assert lmp.failure.startswith("refused: ") and "\n" not in lmp.failure
    assert "too extreme" in lmp.failure and "limits" in lmp.failure
    assert lammps_cells(lmp)[0] == lmp.failure


@pytest.mark.lammps
def test_lammps_relaxed_failure_is_one_line_naming_the_reason(lammps_battery, monkeypatch):
    """A LAMMPS relaxation that cannot converge (its Newton limit at 1) is the row's one-line
    reason; the native columns are unaffected."""
    from coupler.micro.relaxed import lammps_minimiser as lammps_relaxed
    from coupler.validation.extremes_relaxed import check_relaxed
    from coupler.validation.extremes_relaxed_lammps import lammps_cells

    case = CASES["rotation 180 deg x 0.9 I"]
    start = lammps_battery.start(case.rve)
    monkeypatch.setattr(lammps_relaxed, "MAX_ITERATIONS", 1)
    row = check_relaxed(case.rve, case.F, start, lammps_battery.relaxer(case.rve))
    assert row.refusal is None and row.residual <= 1e-12
    lmp = row.lammps
    assert lmp.failure.startswith("LAMMPS relaxation did not converge in 1 Newton iterations")
    assert "\n" not in lmp.failure and not lmp.agrees
    assert lammps_cells(lmp)[0] == f"failed: {lmp.failure}"


@pytest.mark.lammps
def test_lammps_relaxed_row_over_the_contact_bound_is_skipped_with_its_reason(
    lammps_battery, monkeypatch
):
    from coupler.validation import extremes_relaxed_lammps as XL

    monkeypatch.setattr(XL, "MAX_CONTACTS", 100)
    row = lammps_battery(CASES["rotation 180 deg x 0.9 I"])
    assert row.lammps.skipped == (
        "not run: 199 contacts natively, over 100 (a LAMMPS relaxation of that many would "
        "be far over the row budget)"
    )


def test_lammps_relaxed_cells_say_another_minimum_and_mark_a_disagreement():
    """A rearranged row in another minimum says so (not a failure); a deviation beyond the
    tolerance, or another network without FIRE, is marked."""
    from coupler.validation.extremes_relaxed_lammps import LammpsRow, lammps_cells

    same = dict(native=True, iterations=3, fire_steps=0, residual=1e-14)
    other = LammpsRow(**same, same_network=False, fire=True, energies=(2.0, 1.5),
                      network=(150, 148), dev_P=0.3, dev_A=0.5,
                      confirmed=(1e-15, 2e-15))  # fmt: skip
    assert other.other_minimum and not other.agrees
    assert lammps_cells(other)[1] == (
        "another minimum (rearranged): W_LAMMPS / W_native = 0.75, network 148 / 150 "
        "(P 3.0e-01, A 5.0e-01); native from LAMMPS's minimum stays in it: P 1.0e-15, A 2.0e-15"
    )
    left = LammpsRow(**same, same_network=False, fire=True, energies=(2.0, 1.5),
                     confirm_note="native from LAMMPS's minimum left it")  # fmt: skip
    assert lammps_cells(left)[1].endswith("; **native from LAMMPS's minimum left it**")
    off = LammpsRow(**same, same_network=True, dev_P=2e-8, dev_A=1e-9)
    assert not off.agrees and lammps_cells(off)[1] == "**P 2.0e-08, A 1.0e-09**"
    alone = dict(iterations=0, fire_steps=0, residual=1e-14)
    stays = LammpsRow(**alone, confirmed=(float("nan"), float("nan")))
    assert lammps_cells(stays)[1] == "no native answer; native from LAMMPS's state stays in it"
    leaves = LammpsRow(**alone, confirm_note="native from LAMMPS's state leaves it: ...")
    assert lammps_cells(leaves)[1] == (
        "no native answer; **native from LAMMPS's state leaves it: ...**"
    )
    nofire = LammpsRow(**same, same_network=False, fire=False, network=(10, 11), dev_P=0.1)
    assert not nofire.other_minimum and lammps_cells(nofire)[1].startswith("**disagrees**")


@pytest.mark.lammps
def test_lammps_relaxed_worker_gives_the_in_process_row_and_is_ended_past_the_budget(
    lammps_battery, monkeypatch
):
    """The table's worker process (extremes_table.py) answers a row bitwise as in process;
    a call still running past ROW_BUDGET_S + KILL_MARGIN_S (here 0 + 0.001 s) ends the
    worker and the row says so in one line."""
    from coupler.validation import extremes_relaxed_lammps as XL

    case = CASES["rotation 180 deg x 0.9 I"]
    start = lammps_battery.start(case.rve)
    worker = XL.LammpsWorker()
    try:
        row = XL.check_lammps(worker.bound(case.rve), case.F, start.state)
        here = XL.check_lammps(lammps_battery.relaxer(case.rve), case.F, start.state)
        assert row.failure is None and row.residual <= 1e-12
        for name in ("iterations", "fire_steps", "residual", "contacts", "objectivity"):
            assert getattr(row, name) == getattr(here, name)
        monkeypatch.setattr(XL, "ROW_BUDGET_S", 0.0)
        monkeypatch.setattr(XL, "KILL_MARGIN_S", 0.001)
        stopped = XL.check_lammps(worker.bound(case.rve), case.F, start.state)
        assert stopped.failure.startswith("LAMMPS relaxation stopped at the row budget: ")
        assert stopped.failure.endswith("still running after 0.001 s; its process was ended")
        assert worker._pool is None
    finally:
        worker.end()


@pytest.mark.lammps
def test_lammps_relaxed_row_stops_at_its_budget_in_one_line(lammps_battery, monkeypatch):
    from coupler.validation import extremes_relaxed_lammps as XL

    case = CASES["rotation 180 deg x 0.9 I"]
    start = lammps_battery.start(case.rve)
    monkeypatch.setattr(XL, "ROW_BUDGET_S", 0.0)
    row = XL.check_lammps(lammps_battery.relaxer(case.rve), case.F, start.state)
    assert row.failure == (
        "LAMMPS relaxation stopped at the row budget of 0 s (0 evaluations and 0 FIRE runs by then)"
    )
