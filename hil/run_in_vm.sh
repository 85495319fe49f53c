#!/bin/sh
# The HIL suite where this kernel has no SocketCAN: one throwaway qemu VM (virtme-ng) with the
# distribution kernel (it ships vcan), the host's file system shared read-only, out/hil
# shared writable. No KVM needed (--disable-kvm: software emulation); the suite scales its
# time by the measured slowdown. Result: exit status, stdout, out/hil/{rc,calibration.txt,...}.
set -u
cd "$(dirname "$0")/.." || exit 3
VENV=${VENV:-.venv}
OUT=$PWD/out/hil
KERNEL=${HIL_KERNEL:-$(ls /boot/vmlinuz-* 2>/dev/null | sort -V | tail -n 1)}
[ -n "$KERNEL" ] || { echo "HIL: no kernel in /boot (apt-get install linux-image-amd64)"; exit 3; }
command -v "$VENV/bin/vng" >/dev/null || { echo "HIL: $VENV/bin/vng missing"; exit 3; }
rm -rf "$OUT" && mkdir -p "$OUT"
# the host's reference: best of 15 runs 0.3 s apart (about 6 s; one run right after a busy
# moment measured 0.251 s against 0.152-0.18 s idle, and K came out 7 instead of 10-13)
host_cpu=$("$VENV/bin/python" -m tests.hil.calibrate cpu 15 0.3)
echo "HIL: host cpu ${host_cpu} s; booting $KERNEL under qemu (no KVM)"
t0=$(date +%s)
# qemu's TCG (7.2) runs numpy's AVX2/AVX-512 kernels wrongly (np.argsort segfaulted in the
# guest): the guest uses numpy's baseline (x86-64-v2) code paths and OpenBLAS's SSE4 kernels
GUEST_ENV="NPY_DISABLE_CPU_FEATURES='X86_V3 X86_V4 AVX512_ICL AVX512_SPR' OPENBLAS_CORETYPE=Nehalem"
# qemu reopens a regular-file stdout (truncating it): always hand it a pipe
{
    PATH=$PWD/$VENV/bin:$PATH "$VENV/bin/vng" --run "$KERNEL" --disable-kvm --force-9p \
        --memory "${HIL_VM_MEMORY:-1G}" --cpus "${HIL_VM_CPUS:-2}" --rwdir="$OUT" \
        --exec "env HIL_HOST_CPU_S=$host_cpu $GUEST_ENV HIL_OUT=$OUT ${HIL_TIME_SCALE:+HIL_TIME_SCALE=$HIL_TIME_SCALE} ${HIL_LOAD:+HIL_LOAD=$HIL_LOAD} ${HIL_B2B:+HIL_B2B=$HIL_B2B} \
                HIL_PYTEST_ARGS='${HIL_PYTEST_ARGS:-}' sh $PWD/hil/run_suite.sh" </dev/null
    echo $? > "$OUT.vm-rc"
} 2>&1 | cat
vrc=$(cat "$OUT.vm-rc" 2>/dev/null || echo 4)
rc=$(cat "$OUT/rc" 2>/dev/null || echo 4)
echo "HIL: VM exit $vrc, suite exit $rc, $(( $(date +%s) - t0 )) s wall in the VM"
exit "$rc"
