"""benchmarks/bench_cost_model.py, the source of docs/mpi.md's cost model: its macro row
runs and counts what the docs quote (the timings themselves are not tested)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_macro_row_of_the_paper_mesh():
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    script = ROOT / "benchmarks" / "bench_cost_model.py"
    proc = subprocess.run(
        [sys.executable, str(script), "macro", "--refine", "1"],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    row = json.loads(proc.stdout.strip().splitlines()[-1])
    assert (row["elements"], row["gauss_points"], row["unknowns"]) == (380, 1520, 741)
    assert row["status"] == "completed"
    # gravity + one footing step: a few Newton iterations each, plus the start
    assert 3 <= row["iterations"] <= 40
    assert row["assembly_s_per_iteration"] > 0 and row["solve_s_per_iteration"] > 0


def _bench_cost_model():
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "bench_cost_model", ROOT / "benchmarks" / "bench_cost_model.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_gathered_bytes_per_gauss_point_are_those_of_the_response_arrays():
    bench = _bench_cost_model()
    assert (bench.bytes_per_gauss_point(2), bench.bytes_per_gauss_point(3)) == (176, 736)
    for d in (2, 3):
        res = bench._Instant(d).evaluate(np.repeat(np.eye(d)[None], 5, axis=0), tangent=True)
        arrays = (res.energy, res.first_piola, res.tangent, res.contacts)
        assert sum(a.nbytes for a in arrays) == 5 * bench.bytes_per_gauss_point(d)


@pytest.mark.lammps  # packs the 64-sphere RVE with LAMMPS (~10 s)
def test_macro3d_row_of_the_smallest_box():
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    script = ROOT / "benchmarks" / "bench_cost_model.py"
    proc = subprocess.run(
        [sys.executable, str(script), "macro3d", "--sizes", "2"],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    row = json.loads(proc.stdout.strip().splitlines()[-1])
    # 2 x 2 x 2 hexahedra, 8 Gauss points each; 27 nodes x 3 less the rollers' 36 dofs
    assert (row["elements"], row["gauss_points"], row["unknowns"]) == (8, 64, 45)
    assert row["particles"] == 64 and row["status"] == "completed"
    # gravity + two compression steps: a few Newton iterations each, plus the start
    assert 4 <= row["iterations"] <= 30
    assert row["assembly_s_per_iteration"] > 0 and row["solve_s_per_iteration"] > 0
    assert row["micro_us_per_gp"] > 0
