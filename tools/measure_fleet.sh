#!/bin/bash
# tools/measure_fleet.sh LABEL VIEWER_ARGS -- SUPERVISOR_ARGS: a 22 s run; the bridge's CPU over 18 s from 2 s after
# its first status; `fleet --json --for 20` (pinned to CPU 0) beside it for the status delays.
set -u
cd "$(dirname "$0")/.."
label=$1; shift
viewer=(); while [ "$1" != "--" ]; do viewer+=("$1"); shift; done; shift
out=/tmp/m44/$label; rm -rf $out; mkdir -p $out
./target/release/supervisor run --duration 22 --prefix m44$label --report-dir $out/report "$@" 2> $out/stderr &
sup=$!
for i in $(seq 100); do grep -q "on Zenoh as robot\|status" $out/stderr 2>/dev/null && break; sleep 0.1; done
sleep 2
taskset -c 0 ./target/release/stack-tools fleet --json --for 20 "${viewer[@]}" > $out/fleet.json 2>$out/fleet.err &
bp=$(pgrep -f "^[^ ]*bridge-proc.*m44$label" | head -1)
ticks() { awk '{print $14+$15}' /proc/$1/stat; }
t0=$(ticks $bp); s0=$(date +%s.%N)
sleep 18
t1=$(ticks $bp); s1=$(date +%s.%N)
wait
hz=$(getconf CLK_TCK)
echo "$label bridge_cpu_pct $(echo "scale=3; 100*($t1-$t0)/$hz/($s1-$s0)" | bc)"
python3 -c "
import json;v=json.load(open('$out/fleet.json'))
for r in v['robots']: print('$label', r['robot'], 'auth', r['authenticated'], 'delays', r['status_delay_us'])"
