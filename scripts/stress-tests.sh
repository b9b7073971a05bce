#!/usr/bin/env bash
# The test suite on a loaded machine: CPU hogs on every core (two busy loops pinned to each, as
# a build beside the suite would be, at the same priority), then the timing-sensitive tests run
# again and again, and optionally the whole test command once. Prints a line per test with its
# passes and failures, and exits 1 if any test failed even once (a flake is a failure).
#
#   scripts/stress-tests.sh                  # the timing-sensitive tests, 5 times each
#   scripts/stress-tests.sh -n 20 TEST...    # those tests (names as `file::name`), 20 times
#   scripts/stress-tests.sh --full           # also the README's whole test command, once
#   scripts/stress-tests.sh --hogs 0         # no load (to compare)
#
# Run it from the repository's root after the README's test command has made the virtual
# environments (the Python peers need them). Results go to target/stress/ (one log per run).
set -euo pipefail

repeat=5
hogs_per_core=2
full=false
tests=()
while (($#)); do
    case "$1" in
        -n) repeat="$2"; shift 2 ;;
        --hogs) hogs_per_core="$2"; shift 2 ;;
        --full) full=true; shift ;;
        -h|--help) sed -n '2,13p' "$0"; exit 0 ;;
        -*) echo "stress-tests: unknown option \`$1\` (see --help)" >&2; exit 2 ;;
        *) tests+=("$1"); shift ;;
    esac
done
[[ "$repeat" =~ ^[0-9]+$ ]] || { echo "stress-tests: -n wants a count, not \`$repeat\`" >&2; exit 2; }
[[ "$hogs_per_core" =~ ^[0-9]+$ ]] || { echo "stress-tests: --hogs wants a count, not \`$hogs_per_core\`" >&2; exit 2; }

# The tests that have failed under load before (issue 26), and those whose subject is timing.
if ((${#tests[@]} == 0)); then
    tests=(
        bridge::the_full_rig_in_lockstep_over_mavlink_flies_the_paper_for_lqr_and_fl
        bridge::a_bridge_waiting_for_its_controller_reads_its_wire_and_counts_what_came
        bridge::a_paused_vehicle_makes_the_state_invalid_and_the_motors_off_and_a_resumed_one_flies_on
        clean::clean_during_a_live_run_removes_nothing_of_it_and_the_run_flies_on
        fmu::pythonfmu_pendulums_fly_free_under_rust_and_python_controllers
        fmu::a_c_controller_holds_the_pendulum_in_lockstep_and_free_reading_its_signals_by_name
        fmu::a_controller_fmu_flies_a_model_fmu_its_signals_wired_by_name
        faults_stall_rogue::a_stopped_plant_is_reported_lost_then_back_and_its_loop_skips_the_stall_without_a_burst
        betaflight::disarming_stops_the_motors_and_the_body_falls_to_the_ground
        betaflight::a_right_roll_stick_rolls_the_body_right_and_moves_it_right
        bridge_garbage::stranger_flooding_the_bridges_udp_port_is_refused_and_the_flight_flies_on
        bridge_garbage::stranger_flooding_a_listening_bridge_is_counted_and_cannot_hold_off_the_state_timeout
        two_hosts::with_zenoh::a_restarted_controller_is_found_again_over_zenoh
        late_and_lost::
        own_controllers::every_pairing_of_waits_is_woken_by_its_peer_not_left_to_the_fallback
        faults::a_killed_plant_leaves_a_whole_log_without_a_gap_up_to_its_death
        faults_stall_rogue::in_a_free_rig_rogue_samples_published_too_long_ago_are_refused_as_stale
    )
fi

export HIL_PYTHON="${HIL_PYTHON:-$PWD/target/venv/bin/python}"
export HIL_PYTHON_OLD_ICEORYX2="${HIL_PYTHON_OLD_ICEORYX2:-$PWD/target/venv-old-iceoryx2/bin/python}"
out=target/stress
mkdir -p "$out"

echo "stress-tests: building the tests (no load yet)"
# The test binaries are run as built, so that an edit made meanwhile does not rebuild under load.
cargo test --workspace --features zenoh --no-run --message-format=json 2>"$out/build.log" \
    | python3 -c '
import json, sys
for line in sys.stdin:
    m = json.loads(line)
    t = m.get("target", {})
    if m.get("reason") == "compiler-artifact" and m.get("executable") and "test" in t.get("kind", []):
        print(t["name"], m["executable"])
' >"$out/binaries" || {
    echo "stress-tests: the build failed, see $out/build.log" >&2
    exit 1
}
binary() { awk -v n="$1" '$1 == n {print $2; exit}' "$out/binaries"; }

hog_pids=()
stop_hogs() {
    ((${#hog_pids[@]})) && kill "${hog_pids[@]}" 2>/dev/null || true
    hog_pids=()
}
trap stop_hogs EXIT
cores=$(nproc)
for ((c = 0; c < cores; c++)); do
    for ((h = 0; h < hogs_per_core; h++)); do
        taskset -c "$c" bash -c 'while :; do :; done' &
        hog_pids+=("$!")
    done
done
echo "stress-tests: $((cores * hogs_per_core)) busy loops on $cores cores"

failed_any=false
if $full; then
    start=$(date +%s)
    if cargo test --workspace --features zenoh --no-fail-fast >"$out/full.log" 2>&1; then
        verdict=passed
    else
        verdict=FAILED
        failed_any=true
    fi
    passed=$(grep -E '^test result' "$out/full.log" | awk '{p += $4} END {print p + 0}')
    failed=$(grep -E '^test result' "$out/full.log" | awk '{f += $6} END {print f + 0}')
    echo "full test command: $verdict, $passed passed, $failed failed, $(($(date +%s) - start)) s ($out/full.log)"
    grep -E '^test .* FAILED$' "$out/full.log" | sed 's/^/  /' || true
fi

printf '%-110s %6s %6s\n' "test ($repeat runs each)" passed failed
for t in "${tests[@]}"; do
    file=${t%%::*}
    name=${t#*::}
    bin=$(binary "$file")
    [[ -n "$bin" ]] || { echo "stress-tests: no test file \`$file\` (from \`$t\`)" >&2; exit 2; }
    pass=0 fail=0
    for ((i = 1; i <= repeat; i++)); do
        log="$out/${file}-${name//::/-}-$i.log"
        if "$bin" "$name" --test-threads 1 >"$log" 2>&1 \
            && grep -qE '^test result: ok\. [1-9]' "$log"; then
            pass=$((pass + 1))
            rm -f "$log"
        else
            fail=$((fail + 1))
        fi
    done
    ((fail)) && failed_any=true
    printf '%-110s %6d %6d\n' "$t" "$pass" "$fail"
done
stop_hogs
if $failed_any; then
    echo "stress-tests: flakes (logs of the failed runs in $out/)"
    exit 1
fi
echo "stress-tests: no flake"
