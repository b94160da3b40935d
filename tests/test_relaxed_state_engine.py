"""Both relaxed engines share one trial/commit batch
(coupler.micro.state.engine.RelaxedStateEngine):
a batch records a trial per Gauss point, discard forgets them, commit makes them the
start of the next batch, and the last batch's Newton iterations, rattlers and FIRE steps
are kept per Gauss point."""

import numpy as np
import pytest

from coupler.micro import make_engine
from coupler.micro.state.engine import RelaxedStateEngine
from coupler.rve import example_rve_path, load_rve


@pytest.mark.parametrize("name", ["native", pytest.param("lammps", marks=pytest.mark.lammps)])
def test_relaxed_engines_share_the_trial_commit_batch(name):
    if name == "lammps":
        pytest.importorskip("lammps")
    rve = load_rve(example_rve_path())
    F = np.eye(2) + 1e-3 * np.random.default_rng(1).standard_normal((3, 2, 2))
    with make_engine(name, rve, kinematics="relaxed") as eng:
        assert isinstance(eng, RelaxedStateEngine)
        first = eng.evaluate(F, tangent=False)
        store = eng.store
        assert [store.trial(m) is not None for m in range(3)] == [True] * 3
        assert all(store.committed(m) is store.initial for m in range(3))
        for last in (eng.last_iterations, eng.last_rattlers, eng.last_fire_steps):
            assert last.shape == (3,) and last.dtype == np.int64
        assert np.all(eng.last_iterations >= 1)
        eng.discard()
        assert all(store.trial(m) is None for m in range(3))
        again = eng.evaluate(F, tangent=True)  # from the same committed states: the same
        assert np.array_equal(again.first_piola, first.first_piola)
        assert again.tangent.shape == (3, 2, 2, 2, 2)
        trials = [store.trial(m) for m in range(3)]
        assert eng.commit() == 3
        assert [store.committed(m) for m in range(3)] == trials
        net = eng.contacts(F[0])  # Gauss point 0 at its committed state: no trial recorded
        assert store.trial(0) is None and len(net.i) == again.contacts[0]
