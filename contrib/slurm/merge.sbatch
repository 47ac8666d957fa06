#!/bin/bash
# The merge after an array of contrib/slurm/sweep.sbatch: the shards' rows
# in case order, then the summary and maps from them, byte for byte what
# the unsharded sweep writes (`epw sweep merge`). Queued by submit.sh with
# --dependency=afterok on the array.
#
# Arguments: the spec, the output directory the shards wrote into, the
# number of shards. Writes OUT/merged.
#SBATCH --job-name=epw-sweep-merge
#SBATCH --output=epw-sweep-merge-%j.out
set -euo pipefail
spec=${1:?usage: sbatch merge.sbatch SPEC OUT N}
out=${2:?usage: sbatch merge.sbatch SPEC OUT N}
n=${3:?usage: sbatch merge.sbatch SPEC OUT N}
shards=()
for ((k = 0; k < n; k++)); do shards+=("$out/shard-$k"); done
exec "${EPW:-epw}" sweep merge --spec "$spec" --out "$out/merged" "${shards[@]}"
