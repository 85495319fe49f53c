#!/bin/sh
# The HIL suite on a machine with SocketCAN (a Linux laptop, or the throwaway VM of
# run_in_vm.sh): creates vcan0 if needed (root), measures the CPU speed and one CAN
# request/response round trip, chooses the time dilation K, runs tests/hil.
#   HIL_TIME_SCALE=K   force K (default: slowdown x HIL_LOAD rounded up, else 1)
#   HIL_LOAD           the share of one guest core each process needs at K = slowdown
#                      (default 0.5). Measured: on the host at K = 1 mower-sim uses ~0.19
#                      and mower-ctl ~0.23 of a core; 0.5 leaves both room for stalls (the
#                      whole suite passed at K = 13, max simulator lag 233 ms; at 0.5 before
#                      the emitter and the drives' shared bus got cheaper, a 3.4 s start-up
#                      stall once outlasted the drives' consumer time)
#   HIL_HOST_CPU_S     the host's `calibrate cpu` seconds (run_in_vm.sh passes it)
#   HIL_OUT            where logs, candump recordings and results go (default out/hil)
set -u
cd "$(dirname "$0")/.." || exit 3
PY=${PY:-.venv/bin/python}
CH=${HIL_CAN_CHANNEL:-vcan0}
OUT=${HIL_OUT:-$PWD/out/hil}
export HIL_OUT="$OUT" HIL_CAN_CHANNEL="$CH" PYTHONDONTWRITEBYTECODE=1
mkdir -p "$OUT"
t0=$(date +%s)
if [ ! -e "/sys/class/net/$CH" ]; then
    modprobe vcan || { echo "HIL: modprobe vcan failed"; echo 3 > "$OUT/rc"; exit 3; }
    if ! { ip link add dev "$CH" type vcan && ip link set up "$CH"; }; then
        echo "HIL: cannot create $CH (root needed)"; echo 3 > "$OUT/rc"; exit 3
    fi
fi
cpu=$($PY -m tests.hil.calibrate cpu)
rtt=$($PY -m tests.hil.calibrate rtt "$CH")
if [ -n "${HIL_TIME_SCALE:-}" ]; then
    K=$HIL_TIME_SCALE
elif [ -n "${HIL_HOST_CPU_S:-}" ]; then
    K=$($PY -c "import math,sys; a=[float(x) for x in sys.argv[1:]]; print(max(1, math.ceil(a[0] / a[1] * a[2])))" \
        "$cpu" "$HIL_HOST_CPU_S" "${HIL_LOAD:-0.5}")
else
    K=1
fi
# pytest's per-test timeout scales with K (the slowest run is ~90 s of controller time)
TMO=$($PY -c "import sys; print(int(float(sys.argv[1]) * 200 + 300))" "$K")
echo "HIL calibration: cpu ${cpu} s (host ${HIL_HOST_CPU_S:-n/a} s, load ${HIL_LOAD:-0.5}), CAN request/response round trip $(
    $PY -c "import sys; print(round(float(sys.argv[1]) * 1e3, 3))" "$rtt") ms, time scale K=$K" \
    | tee "$OUT/calibration.txt"
# HIL_PYTEST_ARGS is a list of arguments: split on purpose
# shellcheck disable=SC2086
MOWER_TIME_SCALE=$K $PY -m pytest -p no:cacheprovider -m hil tests/hil -v -s -rA \
    --timeout="$TMO" --junitxml="$OUT/junit.xml" ${HIL_PYTEST_ARGS:-}
rc=$?
# the drives' back-to-back suite (tests/drivers, lockstep, no wall-clock bounds) on this
# SocketCAN channel: DriveSet and emulators over real CAN_RAW sockets instead of python-can's
# virtual bus (HIL_B2B=0 skips it)
if [ "${HIL_B2B:-1}" != 0 ]; then
    MOWER_VCAN=$CH $PY -m pytest -p no:cacheprovider tests/drivers/test_drives_b2b.py \
        -k SocketCan -q -rA --junitxml="$OUT/junit-b2b.xml"
    b2b=$?
    echo "HIL: drives back-to-back on $CH exit $b2b" | tee -a "$OUT/calibration.txt"
    [ "$rc" != 0 ] || rc=$b2b
fi
echo "HIL: suite exit $rc, time scale K=$K, $(( $(date +%s) - t0 )) s" | tee -a "$OUT/calibration.txt"
echo $rc > "$OUT/rc"
exit $rc
