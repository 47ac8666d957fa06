#!/bin/bash
# Submits an epw sweep to Slurm as an N-way array and its merge:
#
#   contrib/slurm/submit.sh SPEC OUT N [sbatch options ...]
#
# e.g. contrib/slurm/submit.sh config/sweeps/faults.toml /shared/faults 4 --wait
# OUT must be on a file system every node sees. Prints the two job ids; the
# merged sweep is OUT/merged (cases.csv, summary.json, maps), the same bytes
# as `epw sweep --spec SPEC` writes whole. Options after N go to both
# sbatch calls (--wait makes the merge's sbatch return when it is done).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
spec=${1:?usage: submit.sh SPEC OUT N [sbatch options]}
out=${2:?usage: submit.sh SPEC OUT N [sbatch options]}
n=${3:?usage: submit.sh SPEC OUT N [sbatch options]}
shift 3
wait_opt=()
extra=()
for a in "$@"; do
    if [ "$a" = "--wait" ]; then wait_opt=(--wait); else extra+=("$a"); fi
done
mkdir -p "$out"
array=$(sbatch --parsable "${extra[@]}" --chdir="$out" --array="0-$((n - 1))" "$here/sweep.sbatch" "$spec" "$out")
echo "array job $array"
merge=$(sbatch --parsable "${extra[@]}" "${wait_opt[@]}" --chdir="$out" --dependency="afterok:$array" --kill-on-invalid-dep=yes \
    "$here/merge.sbatch" "$spec" "$out" "$n")
echo "merge job $merge"
