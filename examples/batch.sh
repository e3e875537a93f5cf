#!/bin/sh
# Plan every tape of a directory with the tapeplan CLI alone: map, startpose and the
# closed-loop check (simulate) for each, in name order.  Stops at the first failure with
# that verb's exit code (2 bad input, 3 infeasible, 4 check failed) and prints a summary.
#
#   examples/batch.sh [TAPES_DIR] [OUT_DIR]      (default: tapes/ of this checkout, batch-out/)
#
# Every verb's --json summary is one JSON object on stdout; this script reads them with jq
# (or python3 where jq is missing).  Reruns skip the work whose inputs are unchanged, so a
# second run takes seconds; set TAPEPLAN_FORCE=1 to redo everything.  Extra startpose
# options (e.g. a coarser grid) can be given in TAPEPLAN_STARTPOSE_ARGS.
set -u

root=$(cd "$(dirname "$0")/.." && pwd)
tapes=${1:-$root/tapes}
out=${2:-batch-out}
force=""
[ "${TAPEPLAN_FORCE:-0}" = 1 ] && force="--force"
mkdir -p "$out"

# json FILE EXPR: one value of a JSON file (a jq expression; python3 gets the same paths).
json() {
    if command -v jq >/dev/null 2>&1; then
        jq -r "$2" "$1"
    else
        python3 - "$1" "$2" <<'PY'
import json, re, sys
value, expr = json.load(open(sys.argv[1])), sys.argv[2]
path, _, length = expr.partition("|")
for key, index in re.findall(r"\.(\w+)(?:\[(\d+)\])?", path):
    value = value[key] if not index else value[key][int(index)]
print(len(value) if length.strip() == "length" else value)
PY
    fi
}

# run NAME VERB ARGS…: one verb with --json into $out/NAME.VERB.json; stop on failure.
run() {
    name=$1; verb=$2; shift 2
    # shellcheck disable=SC2086  # $force and the extra options split on purpose
    tapeplan "$verb" "$@" $force --json > "$out/.$name.$verb.json.part"
    code=$?
    if [ "$code" -eq 0 ]; then
        mv "$out/.$name.$verb.json.part" "$out/$name.$verb.json"
    else
        rm -f "$out/.$name.$verb.json.part"
        report
        echo "batch: $name: tapeplan $verb failed with exit code $code (see the error above)" >&2
        exit "$code"
    fi
}

report() {
    printf '%-24s %-22s %8s %8s %8s  %s\n' tape part "length" "|e1|" "force" verdict
    printf '%-24s %-22s %8s %8s %8s\n' "" "" mm mm N
    printf '%s' "$summary"
}

summary=""
count=0
for tape in "$tapes"/*.yaml; do
    [ -e "$tape" ] || { echo "batch: no tapes (*.yaml) in $tapes" >&2; exit 2; }
    stem=$(basename "$tape" .yaml)
    dir="$out/$stem"
    run "$stem" map "$tape" --out "$dir"
    manifest="$dir/$(json "$out/$stem.map.json" .files.manifest)"
    # shellcheck disable=SC2086
    run "$stem" startpose "$manifest" --workers "${TAPEPLAN_WORKERS:-2}" ${TAPEPLAN_STARTPOSE_ARGS:-}
    parts=$(json "$out/$stem.startpose.json" '.parts | length')
    k=0
    while [ "$k" -lt "$parts" ]; do
        plan=$(json "$out/$stem.startpose.json" ".parts[$k].plan_dir")
        part=$(json "$out/$stem.startpose.json" ".parts[$k].part")
        run "$part" simulate "$plan"
        force_n=$(json "$out/$part.simulate.json" .application.normal_force_settled_n.mean)
        e1=$(json "$out/$part.simulate.json" .application.max_abs_e1_mm)
        summary="$summary$(printf '%-24s %-22s %8.1f %8.3f %8.2f  %s' "$stem" "$part" \
            "$(json "$out/$stem.map.json" .length_mm)" "$e1" "$force_n" passed)
"
        k=$((k + 1))
    done
    count=$((count + 1))
done

report
echo "batch: $count tapes planned and checked in $out"
