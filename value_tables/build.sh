#!/usr/bin/env bash
# Rebuild the shipped value tables one at a time, then value_tables/manifest.json.
#   bash value_tables/build.sh                 # all four concepts
#   bash value_tables/build.sh hocbf-hj        # only HOCBF-HJ (after replacing hocbf_params.json)
# WC-HJ and HOCBF-HJ solve the HJ PDE (WENO3 + RK3); Brake and Constant are evaluated in closed
# form at the same nodes (exact; the HJ solver's agreement with them is tested on small grids).
# Logs: value_tables/logs/<concept>.log, one line per time step with an ETA; <concept>.verify.log, the
# oracle figures (tables verify --write stores them in the table).
set -euo pipefail
cd "$(dirname "$0")/.."
concepts=("$@"); [[ ${#concepts[@]} -gt 0 ]] || concepts=(wc-hj hocbf-hj brake constant)
mkdir -p value_tables/logs
for c in "${concepts[@]}"; do
  case $c in
    hocbf-hj) extra=(--params value_tables/hocbf_params.json) ;;
    brake|constant) extra=(--method closed-form) ;;
    *) extra=() ;;
  esac
  nice -n 10 loganalytics tables build --concept "$c" --grid default --accuracy high "${extra[@]}" \
    --out value_tables > "value_tables/logs/$c.log" 2>&1
  tail -n 1 "value_tables/logs/$c.log" >&2
  # the oracles of docs/verify.md, stored in the table's metadata (tables info and manifest.json show them)
  nice -n 10 loganalytics tables verify "value_tables/$c.npz" --write --no-progress > "value_tables/logs/$c.verify.log" 2>&1
  grep -E '^(zero_steering|monotonicity|play|pursuit|closed_form) ' "value_tables/logs/$c.verify.log" >&2 || true
done
python -m loganalytics.reach.manifest value_tables
