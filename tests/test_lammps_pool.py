"""A pool of LAMMPS instances sharing a batch (coupler.micro.pool, the ``threads`` option)."""

import numpy as np
import pytest

from coupler.errors import InadmissibleState, InputError
from coupler.micro import make_engine
from coupler.micro.pool import block_bounds
from coupler.parallel import gauss_point_threads
from coupler.rve import example_rve_path, load_rve

pytestmark = pytest.mark.lammps


@pytest.fixture(scope="module")
def example():
    pytest.importorskip("lammps")
    return load_rve(example_rve_path())


def _batch(M=7, seed=3):
    rng = np.random.default_rng(seed)
    F = np.eye(2) + 0.03 * rng.standard_normal((M, 2, 2))
    F[2] = [[0.97, 0.21], [-0.04, 0.99]]  # a sheared box with its own cell map
    return F


def test_block_bounds_cover_the_batch_in_contiguous_blocks():
    assert block_bounds(7, 3).tolist() == [0, 2, 5, 7]
    for M, parts in [(7, 3), (2, 2), (1520, 2), (5, 5)]:
        b = block_bounds(M, parts)
        assert b[0] == 0 and b[-1] == M and np.all(np.diff(b) >= 1)
        assert np.diff(b).max() - np.diff(b).min() <= 1


@pytest.mark.parametrize("tangent", [True, False])
def test_pooled_response_is_bitwise_the_one_instance_response(example, tangent):
    F = _batch()
    with (
        make_engine("lammps", example, threads=1) as one,
        make_engine("lammps", example, threads=3) as pool,
    ):
        assert one.pool is None and pool.pool is not None
        a = one.evaluate(F, tangent=tangent)
        b = pool.evaluate(F, tangent=tangent)
        assert len(pool.pool.helpers) == 2  # every instance had a block
        again = pool.evaluate(F[::-1], tangent=tangent)  # other blocks, same bits per F
    for x, y, z in [
        (a.energy, b.energy, again.energy[::-1]),
        (a.first_piola, b.first_piola, again.first_piola[::-1]),
        (a.contacts, b.contacts, again.contacts[::-1]),
    ]:
        assert np.array_equal(x, y) and np.array_equal(x, z)
    if tangent:
        assert np.array_equal(a.tangent, b.tangent)
        assert np.array_equal(a.tangent, again.tangent[::-1])
    else:
        assert a.tangent is None and b.tangent is None


@pytest.mark.parametrize("threads", [0, -1, 1.5, "2", True])
def test_threads_option_is_a_positive_integer(example, threads):
    with pytest.raises(InputError, match="threads must be a positive integer") as err:
        make_engine("lammps", example, threads=threads)
    assert "\n" not in str(err.value)


def test_threads_default_to_the_cores_this_process_may_use(example):
    with make_engine("lammps", example) as engine:
        assert engine.threads == gauss_point_threads()


def test_pool_is_closed_with_the_engine(example):
    from mpi4py import MPI

    engine = make_engine("lammps", example, threads=2)
    engine.evaluate(_batch(4))
    (helper,) = engine.pool.helpers
    comm = helper._own_comm
    assert helper.box.lmp is not None and comm != MPI.COMM_SELF
    engine.close()
    assert engine.pool.helpers == [] and engine.pool._executor is None
    assert helper.box.lmp is None and engine.box.lmp is None
    assert comm == MPI.COMM_NULL  # its own communicator freed
    engine.close()  # idempotent
    engine.evaluate(_batch(4)[:2])  # and usable again: fresh instances
    assert len(engine.pool.helpers) == 1
    engine.close()


def test_a_refused_F_is_named_by_its_index_in_the_whole_batch(example):
    F = _batch(6)
    F[4] = 1e-3 * np.eye(2)  # beyond the neighbour-list limits (coupler/lammps/limits.py)
    messages = []
    for threads in (1, 2):
        with make_engine("lammps", example, threads=threads) as engine:
            with pytest.raises(InadmissibleState) as err:
                engine.evaluate(F)
            messages.append(str(err.value))
            good = engine.evaluate(F[:3])  # the engine survives it
            assert np.all(np.isfinite(good.first_piola))
    assert "F[4]" in messages[0] and messages[1] == messages[0]


def _same_states(a, b) -> bool:
    x, y = a.arrays, b.arrays
    return x.keys() == y.keys() and all(np.array_equal(x[k], y[k]) for k in x)


def test_pooled_relaxed_lammps_is_bitwise_one_instance_and_closes(example):
    F = np.eye(2) + 2e-3 * np.random.default_rng(8).standard_normal((5, 2, 2))
    with (
        make_engine("lammps", example, kinematics="relaxed", threads=1) as one,
        make_engine("lammps", example, kinematics="relaxed", threads=3) as pool,
    ):
        assert one.pool is None and pool.threads == 3
        for step in range(2):  # from the start, then from committed trials
            G = F if step == 0 else F @ F
            a, b = one.evaluate(G), pool.evaluate(G)
            for x, y in [(a.energy, b.energy), (a.first_piola, b.first_piola),
                         (a.tangent, b.tangent), (a.contacts, b.contacts)]:  # fmt: skip
                assert np.array_equal(x, y)
            for m in range(len(G)):
                assert _same_states(one.store.trial(m), pool.store.trial(m))
            assert np.array_equal(one.last_iterations, pool.last_iterations)
            one.commit(), pool.commit()
        helpers = list(pool.pool.helpers)
        assert len(helpers) == 2 and all(h.box.lmp is not None for h in helpers)
    assert all(h.box.lmp is None and h._own_comm is None for h in helpers)
    assert pool.pool.helpers == [] and pool.lammps.box.lmp is None


def test_relaxed_threads_option_is_validated(example):
    with pytest.raises(InputError, match="lammps relaxed engine: threads must be a positive"):
        make_engine("lammps", example, kinematics="relaxed", threads=0)
