#!/bin/bash
# One shard of an epw sweep as a Slurm array task: task K of N runs the
# cases i with i mod N = K (`epw sweep --shard K/N`). Submit it with
# contrib/slurm/submit.sh, which also queues the merge; or by hand:
#
#   sbatch --array=0-3 contrib/slurm/sweep.sbatch config/sweeps/faults.toml out/faults
#
# Arguments: the spec, the output directory (shared by every node: each task
# writes OUT/shard-K). EPW names the epw binary (default: epw on PATH).
#SBATCH --job-name=epw-sweep
#SBATCH --output=epw-sweep-%A_%a.out
#SBATCH --cpus-per-task=1
set -euo pipefail
spec=${1:?usage: sbatch --array=0-(N-1) sweep.sbatch SPEC OUT}
out=${2:?usage: sbatch --array=0-(N-1) sweep.sbatch SPEC OUT}
: "${SLURM_ARRAY_TASK_ID:?run as an array job: sbatch --array=0-(N-1)}"
: "${SLURM_ARRAY_TASK_COUNT:?run as an array job: sbatch --array=0-(N-1)}"
# The case rows do not depend on the threads: each task uses what Slurm gave it.
export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1}
exec "${EPW:-epw}" sweep --quiet --spec "$spec" \
    --shard "$SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT" \
    --out "$out/shard-$SLURM_ARRAY_TASK_ID"
