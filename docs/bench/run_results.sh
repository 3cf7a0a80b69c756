#!/usr/bin/env bash
# Reproduces docs/results.md and the README's table: the five methods on the frozen
# generated, real-layout and ROS-map sets (15 runs, 22 minutes on 2 cores). With
# EXTRA=1, also the ObjectNav sets and the reasoner-quality sweep. From the workspace root:
#
#   bash docs/bench/run_results.sh [OUT_DIR]     (default target/results)
#   EXTRA=1 bash docs/bench/run_results.sh       (and the ObjectNav sets and the sweep)
#   FOOTPRINT=1 bash docs/bench/run_results.sh   (and a rectangular base on the real-6 set)
#   SSMG_BLESS=1 cargo test -p ssmg-tests --test e2e docs::   (the tables, from the records,
#                                            once OUT_DIR is copied to docs/bench/results/<commit>)
#
# Each run writes OUT_DIR/<set>_<method>[_<quality>].json (the `--json` object) and a
# folder of per-episode records. Then:
#   python3 docs/bench/results_table.py OUT_DIR/gen100_*.json
#   python3 docs/bench/plot_index.py OUT_DIR docs/results_index.png
# docs/bench/results/<commit>/ keeps each published run: the `--json` objects, and each
# folder's episodes.jsonl gzipped (the analysis scripts read either).
#
# The frozen sets were made with (F=../shared/floorplans, R2V = the first 15 files of
# $F/r2v_vectors in name order):
#   ssmg eval --generate --floorplans generated:house generated:office --episodes 100 --seed 3 --out docs/bench/episodes_generated_100.json
#   ssmg eval --generate --floorplans $F/houseexpo $R2V $F/ros_maps/{aws_small_house,aws_bookstore,tb3_office_raw,nav2_depot,willow_full_0.05}.yaml --episodes 100 --seed 4 --out docs/bench/episodes_real_100.json
#   (the same two with --subtasks 1..1 --kinds object and seeds 5 and 6 for the ObjectNav sets)
set -euo pipefail
OUT=${1:-target/results}
mkdir -p "$OUT"
cargo build --release -q -p ssmg --bin ssmg
SSMG=target/release/ssmg
SETS=docs/bench
METHODS="ssmg-lhp ssmg-lhp-norevisit ssmg-greedy semantic-greedy value-greedy"
run() { # set-name set-file method [quality]
  local q=${4:-strong} tag="$1_$3"
  [ "$q" != strong ] && tag="${tag}_$q"
  "$SSMG" eval --episodes-file "$2" --method "$3" --quality "$q" --jobs 2 --json \
    --out "$OUT/$tag" > "$OUT/$tag.json" 2>/dev/null
  echo "$tag done"
}
for m in $METHODS; do run gen100 $SETS/episodes_generated_100.json $m; done
for m in $METHODS; do run real100 $SETS/episodes_real_100.json $m; done
for m in $METHODS; do run rosmaps60 $SETS/episodes_rosmaps_60.json $m; done
if [ "${FOOTPRINT:-0}" = 1 ]; then
  # The five methods with a 0.5 x 0.4 m rectangle that can back up, beside the disc
  # (the default), on the six real-plan and the 20 generated episodes (20 runs).
  for pair in real6:episodes_real_6 gen20:episodes_generated_20; do
    tag=${pair%%:*} file=$SETS/${pair#*:}.json
    for m in $METHODS; do
      "$SSMG" eval --episodes-file "$file" --method $m --jobs 2 --json \
        --config docs/bench/rectangle.yaml --out "$OUT/${tag}rect_$m" > "$OUT/${tag}rect_$m.json" 2>/dev/null
      echo "${tag}rect_$m done"
      run "$tag" "$file" $m
    done
  done
fi
[ "${EXTRA:-0}" = 1 ] || exit 0
for m in $METHODS; do run objnav_gen100 $SETS/episodes_objectnav_generated_100.json $m; done
for m in $METHODS; do run objnav_real100 $SETS/episodes_objectnav_real_100.json $m; done
for q in weak oracle; do
  run gen100 $SETS/episodes_generated_100.json ssmg-lhp $q
  run gen100 $SETS/episodes_generated_100.json ssmg-greedy $q
done
