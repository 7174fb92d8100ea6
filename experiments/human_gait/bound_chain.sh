#!/usr/bin/env bash
# Continuation along narrowing bounds: from a steady gait, one short 20 s stage per bound
# set (each starts from the last stage's best, moved onto the new bounds), stopping at the
# first stage with no steady walker. Tests whether a parameter can be walked out of its
# gait's range at all, and what the gait does on the way (check the ends with check_gait.py).
#
#   bash experiments/human_gait/bound_chain.sh OUT START SEED "S0_SOL=0:0.045" "S0_SOL=0:0.035 l_off_TA=0.64:1.2"
#
# A stage's word whose name has a dot is a model or cost option (--set), not a bound, so a
# chain can also walk a model option step by step:
#
#   bash experiments/human_gait/bound_chain.sh OUT START SEED contact.normal_stiffness_scale=0.9 \
#       contact.normal_stiffness_scale=0.8
#
# Every stage is find_walking.py --preset human --stages 20:$GENS --restart none --sigma
# $SIGMA (defaults 120 and 0.01) plus $EXTRA; CORES (taskset list) pins it. OUT/cK/ holds stage
# K, OUT/cK.log its log, OUT/chain.log the chain's summary, OUT/end.toml the last steady best.
set -u
out=$1; start=$2; seed=$3; shift 3
mkdir -p "$out"
pin=(); [ -n "${CORES:-}" ] && pin=(taskset -c "$CORES")
k=0
for b in "$@"; do
  bargs=()
  for x in $b; do
    case "${x%%=*}" in *.*) bargs+=(--set "$x");; *) bargs+=(--bounds "$x");; esac
  done
  echo "== stage $k: $b, from $start" >> "$out/chain.log"
  # shellcheck disable=SC2086
  "${pin[@]}" python3 experiments/find_walking/find_walking.py --out "$out/c$k" --seed $((seed + k)) \
      --start "$start" --preset human --stages "20:${GENS:-120}" --restart none \
      --sigma "${SIGMA:-0.01}" "${bargs[@]}" ${EXTRA:-} > "$out/c$k.log" 2>&1
  hist="$out/c$k/stage0_20s/history.csv"
  # the stage's best cost, and the most walkers steady in one of its generations
  read -r best steady < <(python3 -c "import csv,sys; r=list(csv.DictReader(open(sys.argv[1])))
print(min(float(x['best_cost']) for x in r), max(int(x['n_steady']) for x in r))" "$hist" \
      2>/dev/null || echo "inf 0")
  echo "   best cost $best, steady walkers in a generation: at most $steady" >> "$out/chain.log"
  [ "$steady" -gt 0 ] || { echo "   no steady walker: stop" >> "$out/chain.log"; break; }
  start="$out/c$k/stage0_20s/best.toml"; cp "$start" "$out/end.toml"
  k=$((k + 1))
done
echo "== end: $start" >> "$out/chain.log"
