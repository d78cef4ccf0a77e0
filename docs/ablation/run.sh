#!/usr/bin/env bash
# The ablation of docs/research-log.md ("the authors' code, as switches") on our engine, seed 0:
# data on VGLC 1-1, networks trained there, 30 episodes on 1-1 ... 6-1 per cell.
#   docs/ablation/run.sh OUT [ROW...]
# Rows adding the switches one by one: b c d e f g h i j (default: these). Each switch alone on
# the paper's text: explore pad newest canvas fit planner dynamics perfect. On row I's networks
# without sticky actions: sticky. Behaviour cloning on the uniform data of rows C-J: bc.
# A step whose output exists is skipped, so a stopped run resumes where it was. Each row's
# report is OUT/<row>-eval/report.md. SAP overrides the binary (default: cargo's release build).
# Every row's files are laid over the paper-text preset (`--config paper`), which they were
# written against (the defaults have since taken row I's switches).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
out=${1:?usage: run.sh OUT [ROW...]}
shift
rows=${*:-b c d e f g h i j}
sap=${SAP:-"cargo run --release -q --bin sap --"}
levels=""
for w in 1 2 3 4 5 6; do levels="$levels --level mario-$w-1"; done
mkdir -p "$out"
cd "$out"
# `--config paper --config FILE ...` for the row files given (none: the paper's text).
configs() { printf -- '--config paper'; for f in "$@"; do printf -- ' --config %s' "$here/$f"; done; }
step() { local done_file=$1; shift; [ -e "$done_file" ] || { echo "$(date +%T) $*" >&2; "$@"; }; }
collect() { step "$1/trajectories.sapt" $sap collect --env platformer --level mario-1-1 --seed 0 $(configs ${2:-}) --out "$1"; }
# train DATA DIR FIRST_NET NETS [FILE...]
train() { local data=$1 dir=$2 first=$3 nets=$4; shift 4
  step "$dir/$first.safetensors" $sap train --env platformer --data "$data" --nets "$nets" --seed 0 $(configs "$@") --out "$dir"; }
models() { mkdir -p "$1"; local dir=$1; shift; for f in "$@"; do [ -e "$dir/$(basename "$f")" ] || cp "$f" "$dir/"; done; }
# evaluate MODELS METHODS OUT [FILE...]
evaluate() { local dir=$1 methods=$2 dest=$3; shift 3
  step "$dest/report.md" $sap eval --env platformer --models "$dir" $levels --methods "$methods" --episodes 30 $(configs "$@") --out "$dest"; }

collect runner
collect uniform c.toml
# The dynamics models rows share, trained when a row first needs one.
runner_dyn() { train runner runner-dyn dynamics dynamics; }
uniform_dyn() { train uniform uniform-dyn dynamics dynamics c.toml; }
authors_dyn() { train uniform fh dynamics dynamics f.toml; }
paper_models() { runner_dyn; train runner paper-nets sap sap,sap-nospatial; models paper-nets runner-dyn/dynamics.safetensors; }
for row in $rows; do
  case $row in
    b) runner_dyn; train runner b sap sap b.toml; models b runner-dyn/dynamics.safetensors
       evaluate b sap b-eval b.toml ;;
    c) uniform_dyn; train uniform c sap sap c.toml; models c uniform-dyn/dynamics.safetensors
       evaluate c sap,mbhp c-eval c.toml ;;
    d) uniform_dyn; train uniform c sap sap c.toml; models c uniform-dyn/dynamics.safetensors
       evaluate c sap,mbhp d-eval d.toml ;;
    e) uniform_dyn; train uniform e sap sap,sap-nospatial e.toml; models e uniform-dyn/dynamics.safetensors
       evaluate e sap,sap-nospatial e-eval c.toml ;;
    f) uniform_dyn; train uniform fh sap sap,dynamics f.toml
       models f fh/sap.safetensors fh/exploration.json uniform-dyn/dynamics.safetensors
       evaluate f sap f-eval c.toml ;;
    g) uniform_dyn; train uniform g sap sap,sap-nospatial g.toml; models g uniform-dyn/dynamics.safetensors
       evaluate g sap,sap-nospatial g-eval c.toml ;;
    h|i) train uniform g sap sap,sap-nospatial g.toml; authors_dyn
       models h g/sap.safetensors g/sap-nospatial.safetensors g/exploration.json fh/dynamics.safetensors
       if [ "$row" = h ]; then evaluate h sap,mbhp,sap-nospatial h-eval h.toml
       else evaluate h sap,mbhp,sap-nospatial i-eval i.toml; fi ;;
    j) train uniform j sap sap j.toml; authors_dyn
       models j fh/dynamics.safetensors
       evaluate j sap j-eval i.toml ;;
    explore) uniform_dyn; train uniform x-explore sap sap,sap-nospatial,bc alone-explore.toml
       models x-explore uniform-dyn/dynamics.safetensors
       evaluate x-explore sap,sap-nospatial,bc x-explore-eval alone-explore.toml ;;
    pad|canvas|fit) runner_dyn; train runner "x-$row" sap sap "alone-$row.toml"
       models "x-$row" runner-dyn/dynamics.safetensors
       evaluate "x-$row" sap "x-$row-eval" "alone-$row.toml" ;;
    newest) runner_dyn; train runner x-newest sap sap,sap-nospatial alone-newest.toml
       models x-newest runner-dyn/dynamics.safetensors
       evaluate x-newest sap,sap-nospatial x-newest-eval alone-newest.toml ;;
    planner) paper_models
       evaluate paper-nets sap,mbhp,sap-nospatial x-planner-eval alone-planner.toml ;;
    dynamics) paper_models; train runner x-dyn dynamics dynamics alone-dynamics.toml
       models x-dyn paper-nets/sap.safetensors paper-nets/sap-nospatial.safetensors paper-nets/exploration.json
       evaluate x-dyn sap,mbhp,sap-nospatial x-dynamics-eval alone-dynamics.toml ;;
    perfect) paper_models
       evaluate paper-nets sap-perfect x-frozen-eval
       evaluate paper-nets sap-perfect x-perfect-eval alone-perfect.toml ;;
    sticky) train uniform g sap sap,sap-nospatial g.toml; authors_dyn
       models h g/sap.safetensors g/sap-nospatial.safetensors g/exploration.json fh/dynamics.safetensors
       evaluate h sap,mbhp,sap-nospatial sticky-eval i.toml sticky0.toml ;;
    bc) train uniform bc-uniform bc bc c.toml
       evaluate bc-uniform bc bc-uniform-eval c.toml ;;
    *) echo "unknown row $row" >&2; exit 2 ;;
  esac
done
