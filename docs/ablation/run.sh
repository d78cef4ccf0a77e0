#!/usr/bin/env bash
# The ablation of docs/research-log.md ("the authors' code, as switches") on our engine, seed 0:
# data on VGLC 1-1, networks trained there, 30 episodes on 1-1 ... 6-1 per cell.
#   docs/ablation/run.sh OUT [ROW...]    (rows: b c d e f g h i; default: all)
# A step whose output exists is skipped, so a stopped run resumes where it was. Each row's
# report is OUT/<row>-eval/report.md. SAP overrides the binary (default: cargo's release build).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
out=${1:?usage: run.sh OUT [ROW...]}
shift
rows=${*:-b c d e f g h i}
sap=${SAP:-"cargo run --release -q --bin sap --"}
levels=""
for w in 1 2 3 4 5 6; do levels="$levels --level mario-$w-1"; done
mkdir -p "$out"
cd "$out"
step() { local done_file=$1; shift; [ -e "$done_file" ] || { echo "$(date +%T) $*" >&2; "$@"; }; }
collect() { step "$1/trajectories.sapt" $sap collect --env platformer --level mario-1-1 --seed 0 ${2:+--config "$here/$2"} --out "$1"; }
train() { step "$2/$3.safetensors" $sap train --env platformer --data "$1" --nets "$4" --seed 0 ${5:+--config "$here/$5"} --out "$2"; }
models() { mkdir -p "$1"; shift; for f in "$@"; do [ -e "$1/$(basename "$f")" ] || cp "$f" "$1/"; done; }
evaluate() { step "$4/report.md" $sap eval --env platformer --models "$1" $levels --methods "$2" --episodes 30 --config "$here/$3" --out "$4"; }

collect runner
collect uniform c.toml
train runner runner-dyn dynamics dynamics
train uniform uniform-dyn dynamics dynamics c.toml
for row in $rows; do
  case $row in
    b) train runner b sap sap b.toml; models b runner-dyn/dynamics.safetensors
       evaluate b sap b.toml b-eval ;;
    c) train uniform c sap sap c.toml; models c uniform-dyn/dynamics.safetensors
       evaluate c sap,mbhp c.toml c-eval ;;
    d) train uniform c sap sap c.toml; models c uniform-dyn/dynamics.safetensors
       evaluate c sap,mbhp d.toml d-eval ;;
    e) train uniform e sap sap,sap-nospatial e.toml; models e uniform-dyn/dynamics.safetensors
       evaluate e sap,sap-nospatial c.toml e-eval ;;
    f) train uniform fh dynamics sap,dynamics f.toml
       models f fh/sap.safetensors fh/exploration.json uniform-dyn/dynamics.safetensors
       evaluate f sap c.toml f-eval ;;
    g) train uniform g sap sap,sap-nospatial g.toml; models g uniform-dyn/dynamics.safetensors
       evaluate g sap,sap-nospatial c.toml g-eval ;;
    h|i) train uniform g sap sap,sap-nospatial g.toml; train uniform fh dynamics sap,dynamics f.toml
       models h g/sap.safetensors g/sap-nospatial.safetensors g/exploration.json fh/dynamics.safetensors
       if [ "$row" = h ]; then evaluate h sap,mbhp,sap-nospatial h.toml h-eval
       else evaluate h sap,mbhp,sap-nospatial i.toml i-eval; fi ;;
    *) echo "unknown row $row" >&2; exit 2 ;;
  esac
done
