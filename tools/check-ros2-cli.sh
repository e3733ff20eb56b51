#!/usr/bin/env bash
# The project as a ROS user drives it, with the real ROS 2 CLI: launch one machine under /top, then node list,
# the Identify action with feedback, lifecycle, a read-only parameter, a sample's header, SIGINT.
# Not part of `make test` (no ros2 CLI or launch among the wheels). Needs `ros2` on PATH: on a ROS install,
# source /opt/ros/jazzy/setup.bash and install/setup.bash; elsewhere, ros2cli and launch_ros built from the
# Jazzy sources over this build, then their environment sourced. Exit 0: every step as expected; 1: a step failed
# (each failure is named); 77: no ros2 on PATH. Uses $ROS_DOMAIN_ID (default: one from this script's pid);
# CHECK_ROS2_CLI_LOGS=DIR keeps every step's output there.
set -u -m      # -m: the launch runs as a job of its own, which (unlike a plain background job) takes SIGINT

NS=/top
if ! command -v ros2 >/dev/null 2>&1; then
    echo "check-ros2-cli: skipped: needs the real ROS 2 CLI (ros2) on PATH, none here (this check is outside make test)"
    exit 77
fi
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( 10 + $$ % 90 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
WORK=${CHECK_ROS2_CLI_LOGS:-$(mktemp -d)}
mkdir -p "$WORK"
FAILED=()
LAUNCH_PID=""

say() { printf 'check-ros2-cli: %s\n' "$*"; }
pass() { say "ok   $1"; }
fail() { say "FAIL $1"; FAILED+=("$1"); }
# expect STEP OUTPUT_FILE PATTERN...: every (extended) pattern is in the output
expect() {
    local step=$1 out=$2 missing=""
    shift 2
    for pattern in "$@"; do
        grep -Eq -- "$pattern" "$out" || missing+=" '$pattern'"
    done
    if [ -z "$missing" ]; then pass "$step"; else fail "$step: missing$missing in: $(tr '\n' ' ' < "$out" | cut -c1-600)"; fi
}
cleanup() {
    if [ -n "$LAUNCH_PID" ] && kill -0 "$LAUNCH_PID" 2>/dev/null; then
        kill -TERM -- "-$LAUNCH_PID" 2>/dev/null
        sleep 2
        kill -KILL -- "-$LAUNCH_PID" 2>/dev/null
    fi
    ros2 daemon stop >/dev/null 2>&1
    [ -n "${CHECK_ROS2_CLI_LOGS:-}" ] || rm -rf "$WORK"
}
trap cleanup EXIT

say "domain $ROS_DOMAIN_ID; ros2 at $(command -v ros2)"
ros2 daemon stop >/dev/null 2>&1
ros2 daemon start >/dev/null 2>&1

# 1. launch, then the nodes under /top
ros2 launch planer_bringup machine.launch.py driver:=sim namespace:=$NS >"$WORK/launch.log" 2>&1 &
LAUNCH_PID=$!
NODES=(spindle_plant runout_reference lqg_controller dps_camera dps_pipeline defect_classifier)
for _ in $(seq 60); do
    ros2 node list >"$WORK/nodes.txt" 2>&1
    all=1
    for n in "${NODES[@]}"; do grep -qx "$NS/$n" "$WORK/nodes.txt" || all=0; done
    [ $all = 1 ] && break
    kill -0 "$LAUNCH_PID" 2>/dev/null || break
    sleep 2
done
expect "ros2 node list shows the nodes under $NS" "$WORK/nodes.txt" "${NODES[@]/#/^$NS/}"
for _ in $(seq 30); do        # the managed nodes come up through the launch's lifecycle events
    ros2 lifecycle get $NS/lqg_controller >"$WORK/state.txt" 2>&1
    grep -q '^active' "$WORK/state.txt" && break
    sleep 2
done
expect "launch brought $NS/lqg_controller up to active (configure, activate)" "$WORK/state.txt" '^active'

# 2. the Identify action, with feedback
timeout 300 ros2 action send_goal $NS/spindle/identify planer_msgs/action/Identify '{}' --feedback \
    >"$WORK/identify.txt" 2>&1
expect "ros2 action send_goal $NS/spindle/identify --feedback: feedback, then success" "$WORK/identify.txt" \
    '^Feedback:' 'phase_name: sweep' 'phase_name: fit' 'progress: ' 'Goal finished with status: SUCCEEDED' \
    'success: true' 'message: order [0-9], fit'

# 3. lifecycle: deactivate, then activate
for verb in deactivate activate; do
    ros2 lifecycle set $NS/lqg_controller $verb >"$WORK/$verb.txt" 2>&1
    ros2 lifecycle get $NS/lqg_controller >>"$WORK/$verb.txt" 2>&1
    want=$([ $verb = deactivate ] && echo inactive || echo active)
    expect "ros2 lifecycle set $NS/lqg_controller $verb" "$WORK/$verb.txt" 'Transitioning successful' "^$want \["
done

# 4. a parameter read at start only is refused as read-only
ros2 param set $NS/dps_pipeline k1 -0.2 >"$WORK/param.txt" 2>&1
if grep -q 'Set parameter successful' "$WORK/param.txt"; then
    fail "ros2 param set $NS/dps_pipeline k1 -0.2 was accepted: $(cat "$WORK/param.txt")"
else
    expect "ros2 param set $NS/dps_pipeline k1 -0.2 refused as read-only" "$WORK/param.txt" 'Setting parameter failed' \
        'read-only'
fi

# 5. a sample carries a std_msgs/Header with its frame
timeout 60 ros2 topic echo $NS/spindle/sample --once >"$WORK/sample.txt" 2>&1
expect "ros2 topic echo $NS/spindle/sample --once: a header with its frame" "$WORK/sample.txt" '^header:' \
    '^  frame_id: .+'

# 6. SIGINT stops the launch and every node cleanly
kill -INT "$LAUNCH_PID"
code=""
for _ in $(seq 30); do
    if ! kill -0 "$LAUNCH_PID" 2>/dev/null; then wait "$LAUNCH_PID"; code=$?; break; fi
    sleep 1
done
if [ -z "$code" ]; then
    fail "the launch did not stop within 30 s of SIGINT"
else
    LAUNCH_PID=""
    clean=$(grep -c 'process has finished cleanly' "$WORK/launch.log")
    if [ "$code" = 0 ] && [ "$clean" = "${#NODES[@]}" ] && ! grep -Eq 'Traceback|\[FATAL\]|exit code [1-9-]' "$WORK/launch.log"; then
        pass "SIGINT: the launch exited 0, all ${#NODES[@]} nodes finished cleanly"
    else
        fail "SIGINT: launch exit $code, $clean of ${#NODES[@]} nodes finished cleanly: $(grep -E 'Traceback|FATAL|exit code|finished' "$WORK/launch.log" | tr '\n' ' ' | cut -c1-600)"
    fi
fi

if [ ${#FAILED[@]} -gt 0 ]; then
    say "${#FAILED[@]} step(s) failed"
    exit 1
fi
say "every step as expected"
