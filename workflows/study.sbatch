#!/bin/bash
# The RVE study (Figs. 4-5) as a SLURM job array: one array element per
# (RVE file, load case) task.  Run from a prepared study folder OUT:
#
#   twoscale rve study --print-sbatch > study.sbatch     # this script (package data)
#   N=$(twoscale rve study --out "$OUT" --prepare)       # sets + OUT/tasks.json, prints N
#   jid=$(sbatch --parsable --array=0-$((N-1)) --export=ALL,OUT="$OUT" study.sbatch)
#   sbatch --dependency=afterany:$jid --export=ALL,OUT="$OUT" \
#          --wrap 'twoscale rve study --out "$OUT" --merge'
#
# Indices are 0-based (task K of 'twoscale rve study --out OUT --list-tasks').
# A finished task is skipped, so resubmitting the whole array (or
# --array=K1,K2 for the ones that failed) redoes only what is missing.
# See docs/study.md.
#SBATCH --job-name=rve-study
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=1
#SBATCH --mem=2G
#SBATCH --time=00:15:00
#SBATCH --output=rve-study_%A_%a.out

set -euo pipefail
: "${OUT:?set OUT to the prepared study folder (sbatch --export=ALL,OUT=...)}"
: "${SLURM_ARRAY_TASK_ID:?submit this script as a job array (sbatch --array=0-N)}"
# one task per core: keep numba/BLAS to the cores SLURM gave this element
export NUMBA_NUM_THREADS="${SLURM_CPUS_PER_TASK:-1}"
export OMP_NUM_THREADS="${SLURM_CPUS_PER_TASK:-1}"
# the task index comes from SLURM_ARRAY_TASK_ID; engine and increments from OUT/tasks.json
exec twoscale rve study --out "$OUT"
