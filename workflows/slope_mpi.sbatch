#!/bin/bash
# The slope on several MPI ranks under SLURM (docs/mpi.md, "On a cluster").
# Printed filled in by 'twoscale slope --print-sbatch --ranks R --out OUT [...]'.
# Each rank evaluates a block of the Gauss points (LAMMPS on one core per rank,
# or the native kernel with --cpus-per-task numba threads); rank 0 writes OUT.
# After every converged load step a checkpoint is written beside OUT, so the
# job resumes with --restart when it is requeued or resubmitted. With --wall-limit
# SECONDS (below --time by more than one load step) or at SIGTERM the run stops
# cleanly, writes OUT with a STOPPED report and exits 3 (docs/slope.md).
#
#   sbatch slope_mpi.sbatch
#
# Edit the resources below for your cluster.
#SBATCH --job-name=slope-mpi
#SBATCH --ntasks=@RANKS@
#SBATCH --cpus-per-task=1
#SBATCH --mem-per-cpu=2G
#SBATCH --time=04:00:00
#SBATCH --output=slope-mpi_%j.out

set -euo pipefail
OUT=@OUT@
@ACTIVATE@
# The site's MPI, the one mpi4py was built against (docs/mpi.md), e.g.:
# module load openmpi
export NUMBA_NUM_THREADS="${SLURM_CPUS_PER_TASK:-1}"
export OMP_NUM_THREADS="${SLURM_CPUS_PER_TASK:-1}"
args=(slope --out "$OUT" @ARGS@)
checkpoint="$(dirname "$OUT")/.$(basename "$OUT").checkpoint.h5"
if [[ -f "$checkpoint" || -f "$OUT/checkpoint.h5" ]]; then
    args+=(--restart)  # resume after the last converged step
fi
# --cpu-bind=none: each rank sees the node's cores of the job and takes its share
# (cores / ranks on the node numba threads, coupler/parallel.py); bound to its own
# --cpus-per-task cores it would divide those by the ranks on the node and run 1 thread
exec srun --cpu-bind=none twoscale "${args[@]}"
