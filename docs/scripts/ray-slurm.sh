#!/bin/bash
# A recipe on a Ray cluster of SLURM nodes (docs/scale.md): the Ray head on the job's first node,
# a Ray worker on each other node, the recipe driven from the first node.
#
#   sbatch --nodes=4 --cpus-per-task=32 docs/scripts/ray-slurm.sh RECIPE.yaml [recipe run options]
#
# Submit from the project folder, which must be on a filesystem every node mounts at the same
# path, with hrirobust installed in its .venv (`make install` once, from a login node).
#SBATCH --job-name=hrirobust-ray
#SBATCH --nodes=2
#SBATCH --ntasks-per-node=1
#SBATCH --cpus-per-task=16
#SBATCH --time=04:00:00
#SBATCH --output=ray-%j.log
set -euo pipefail

recipe=${1:?usage: sbatch docs/scripts/ray-slurm.sh RECIPE.yaml [recipe run options]}
shift
port=${RAY_PORT:-6379}
cd "$SLURM_SUBMIT_DIR"
source .venv/bin/activate
export RAY_USAGE_STATS_ENABLED=0

mapfile -t nodes < <(scontrol show hostnames "$SLURM_JOB_NODELIST")
head=${nodes[0]}
head_ip=$(srun --nodes=1 --ntasks=1 -w "$head" hostname --ip-address | awk '{print $1}')
address=$head_ip:$port

# --block keeps each node in the foreground of its srun step, so the nodes end with the job
srun --nodes=1 --ntasks=1 -w "$head" \
  ray start --head --node-ip-address="$head_ip" --port="$port" \
  --num-cpus="$SLURM_CPUS_PER_TASK" --disable-usage-stats --block &
for _ in $(seq 60); do ray status --address="$address" >/dev/null 2>&1 && break; sleep 2; done
ray status --address="$address" >/dev/null || { echo "ray: no head at $address" >&2; exit 1; }
for node in "${nodes[@]:1}"; do
  srun --nodes=1 --ntasks=1 -w "$node" \
    ray start --address="$address" --num-cpus="$SLURM_CPUS_PER_TASK" --disable-usage-stats --block &
done

# wait (at most 5 minutes) until every node has joined
want=${#nodes[@]}
for _ in $(seq 150); do
  have=$(python -c "import ray, sys; ray.init(address=sys.argv[1], logging_level='ERROR'); \
print(sum(n['Alive'] for n in ray.nodes()))" "$address" 2>/dev/null || echo 0)
  [ "$have" -ge "$want" ] && break
  sleep 2
done
echo "ray: $have of $want nodes at $address"

# the Ray nodes end with the job's srun steps when this script exits (no `ray stop`: it would
# stop every Ray of this user on the node, another job's too)
exec hrirobust recipe run "$recipe" --executor ray --address "$address" \
  --jobs $((want * SLURM_CPUS_PER_TASK)) "$@"
