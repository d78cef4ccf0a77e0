#!/usr/bin/env bash
# Load test of the explorer on loopback (needs wrk: apt-get install wrk):
# 60 s at 32 connections on the heatmap endpoint, then 30 s of rollouts at
# four times the worker count. Prints status counts and latency percentiles.
# Usage: web/tests/load.sh [path/to/sap]   (default target/release/sap)
set -euo pipefail
cd "$(dirname "$0")/../.."
sap=${1:-target/release/sap}
data=$(mktemp -d)
"$sap" serve --addr 127.0.0.1:0 --data "$data" > "$data/out" 2> "$data/err" &
pid=$!
trap 'kill $pid; rm -rf "$data"' EXIT
for _ in $(seq 100); do
  url=$(sed -n 's/^SAP Explorer at //p' "$data/out")
  [ -n "$url" ] && break
  sleep 0.1
done
[ -n "$url" ] || { echo "the server did not start" >&2; cat "$data/err" >&2; exit 1; }
workers=$(curl -s "${url}api/limits" | sed -n 's/.*"workers":\([0-9]*\).*/\1/p')
echo "== heatmap: 60 s, 32 connections ($url, $workers workers)"
wrk -t2 -c32 -d60s --timeout 10s -s web/tests/load.lua "$url" -- heatmap
echo "== rollouts: 30 s, $((4 * workers)) connections"
wrk -t2 -c$((4 * workers)) -d30s --timeout 30s -s web/tests/load.lua "$url" -- rollout
