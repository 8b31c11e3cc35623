#!/usr/bin/env bash
# Regenerates kl.json / kl.md here: the IQL mouse policy (3000 updates on the shipped mouse episodes) against every
# finished tdmpc2 and vp_tdmpc2 run of the CPU reproduction sweep. Run from the repository root.
set -euo pipefail
SWEEP=${SWEEP:-outputs/reproduce/cpu}
REF=${REF:-outputs/policy_kl/iql}
[ -f "$REF/checkpoint.pt" ] || python -m training.train agent=iql total_steps=3000 hydra.run.dir="$REF"
agents=()
for d in "$SWEEP"/experiment=tdmpc2,* "$SWEEP"/experiment=vp_tdmpc2,*; do
  python -c "import json,sys; sys.exit(0 if json.load(open('$d/summary.json')).get('finished') else 1)" 2>/dev/null \
    && agents+=("'$d'")
done
list=$(IFS=,; echo "${agents[*]}")
python -m training.policy_kl reference="$REF" "agents=[$list]" hydra.run.dir=results/policy_kl
rm -f results/policy_kl/policy_kl.log
