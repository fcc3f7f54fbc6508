#!/usr/bin/env bash
# One chunk of an l3d-hdr sequence per Slurm array task. Submit N chunks,
# then merge the chunks' frames once they have all ended:
#
#   jid=$(sbatch --parsable --array=1-16 scripts/slurm-sequence.sbatch \
#         'shots/a.%04d.exr' out/a --keyframe-interval 24 --preset led-lcd)
#   sbatch --dependency=afterany:$jid --wrap 'l3d-hdr sequence-report out/a'
#
# Arguments: the frame pattern (or folder), the output folder, then any
# decompose-sequence options. Every task must see the same folders (a
# shared filesystem). A task that fails or is preempted can be resubmitted
# as it is (sbatch --array=7 ...): its finished frames are skipped.
# With --keyframe-interval the chunks are independent and the merged
# result does not depend on the order the tasks ran in; without it a
# chunk whose previous chunk has not finished starts cold (sequence-report
# lists those frames).
#SBATCH --job-name=l3d-hdr-sequence
#SBATCH --cpus-per-task=8
#SBATCH --mem=16G
#SBATCH --time=04:00:00
#SBATCH --output=l3d-hdr-%A_%a.log
set -euo pipefail
if [ "$#" -lt 2 ]; then
  echo "usage: sbatch --array=1-N $0 PATTERN OUTPUT [decompose-sequence options]" >&2
  exit 2
fi
pattern=$1
output=$2
shift 2
k=${SLURM_ARRAY_TASK_ID:?run as a Slurm array job (sbatch --array=1-N)}
n=${SLURM_ARRAY_TASK_COUNT:-${SLURM_ARRAY_TASK_MAX:?}}
export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-0}
exec "${L3D_HDR:-l3d-hdr}" -q decompose-sequence "$pattern" -o "$output" --chunk "$k/$n" "$@"
