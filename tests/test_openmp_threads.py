"""LAMMPS and the native kernel share one OpenMP runtime without slowing each other.

The LAMMPS wheel's liblammps is loaded RTLD_GLOBAL with its bundled libgomp;
numba's ``omp`` threading layer then binds to that runtime, and launching its
pool raised the OpenMP thread count of LAMMPS's own regions (DomainOMP in
every change_box and run) from 1 to the core count: 2.7-3.7x slower LAMMPS
evaluations afterwards (issue 10).  The check runs in a fresh process so that
the load order (LAMMPS first, numba's pool second) is the one of the slope
driver, whatever earlier tests imported.
"""

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.lammps

SCRIPT = r"""
import json
import numpy as np
import numba
from numba import njit, prange
from coupler import load_rve
from coupler.rve import example_rve_path
from coupler.micro import make_engine

@njit(parallel=True)
def team(n):
    out = np.empty(n, np.int64)
    for k in prange(n):
        s = 0.0
        for q in range(20000):
            s += np.sqrt(q + k)
        out[k] = numba.get_thread_id() + (0 if s >= 0.0 else 1)
    return out

rve = load_rve(example_rve_path())
F = np.array([[0.99, 0.01], [0.0, 0.99]])
out = {}
with make_engine("lammps", rve) as lam, make_engine("native", rve) as nat:
    lam.evaluate(F, tangent=True)
    lmp = lam.box.lmp
    out["lammps_nthreads"] = int(lmp.extract_setting("nthreads"))
    nat.evaluate(np.stack([F] * 8), tangent=False)  # launches numba's pool
    out["team_after_native"] = len(set(team(64).tolist()))
    lam.evaluate(F, tangent=True)
    out["omp_threads_in_lammps"] = int(lmp.lib.omp_get_max_threads())
    out["team_after_lammps"] = len(set(team(64).tolist()))
    out["numba_threads"] = numba.get_num_threads()  # not earlier: it launches the pool
print(json.dumps(out))
"""


def test_lammps_regions_keep_lammps_thread_count_after_numba_pool_and_numba_keeps_its_team():
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=300, check=True
    )
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    # before the fix, omp_threads_in_lammps was numba's count (2 on 2 cores)
    assert out["omp_threads_in_lammps"] == out["lammps_nthreads"] == 1
    assert out["team_after_native"] == out["numba_threads"]
    assert out["team_after_lammps"] == out["numba_threads"]
