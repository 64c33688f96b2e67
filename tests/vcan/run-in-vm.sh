#!/usr/bin/env bash
# The real-kernel SocketCAN tier: `pytest -m vcan tests/vcan` on vcan0.
#
#   tests/vcan/run-in-vm.sh          run the tier (on the host's vcan0 if it is up, else in a micro-VM)
#   tests/vcan/run-in-vm.sh --prepare     only what comes before the boot (packages, virtme-ng,
#                                         the kernel image, the guest's kernels and bytecode):
#                                         ./rig test does it while the main suite runs
#   tests/vcan/run-in-vm.sh --guest DIR   (inside the VM only) bring up vcan0 and run the tests
#
# Where vcan0 is up on the host (a lab PC, a CI runner with vcan), the tests run directly.
# Elsewhere (a kernel without CAN, as on the development machines) a throw-away QEMU VM boots
# Debian's stock kernel over the host's file system, read-only, so .venv runs in it unchanged;
# see /work/shared/design/VCAN_VM.md for the measured facts behind every option below.
#
# Exit status: pytest's (0 all passed), 77 when neither way is possible here (the reason is
# printed), 70 when the VM did not get as far as running the tests, 124 when the tier overran
# its time budget (HIL_VCAN_BUDGET_S, default 2700 s from the script's start, installs
# included: the tier's budget in CI is 15 minutes).
# The last line always starts with "vcan tier:" and says what happened (./rig test repeats it).
#
# Environment: HIL_VCAN_VM=0 never boots a VM (skip unless vcan0 is up); HIL_VCAN_CACHE holds
# vng's virtual environment and the extracted kernel (default ~/.cache/hil-vcan);
# HIL_VCAN_OUT the results folder the guest writes (default runs/vcan).
# Ctrl-C, SIGTERM or SIGHUP stop the VM too (exit 130, 143, 143), with a "vcan tier:" line.
set -uo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
py="$here/.venv/bin/python"
EXIT_IMPOSSIBLE=77
EXIT_NO_TESTS_RAN=70
PYTEST_ARGS=(-m vcan -v -rs --durations=8 -p no:hypothesispytest)  # hypothesis: no test here uses it, and its import is seconds under TCG
T_START=$(date +%s)

say() { printf 'run-in-vm: %s\n' "$*"; }
summary() { printf 'vcan tier: %s\n' "$*"; }
now() { date +%s.%N; }
elapsed() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.1f", b - a }'; }

# one half of the tier in the guest: a network namespace with lo and a vcan0 of its own, pytest
# on the files given, its lines prefixed with the half's name
half() {
    local out="$1" name="$2"
    shift 2
    unshare --net sh -c 'ip link set lo up && ip link add dev vcan0 type vcan && ip link set up vcan0 && exec "$@"' sh \
        "$py" -m pytest "${PYTEST_ARGS[@]}" "$@" -p no:cacheprovider --basetemp="$out/basetemp-$name" \
        --junitxml="$out/junit-$name.xml" -o junit_family=xunit1 2>&1 | sed -u "s/^/[$name] /"
    return "${PIPESTATUS[0]}"
}

# ---------------------------------------------------------------------------------- the guest
if [ "${1:-}" = "--guest" ]; then
    out="$2"
    cd "$here"
    echo "@@guest-start@@ uptime $(cut -d' ' -f1 /proc/uptime) s"
    echo "guest kernel: $(uname -r)"
    uname -r >"$out/kernel"
    if ! { modprobe vcan && ip link add dev vcan0 type vcan && ip link set up vcan0; }; then
        echo "guest: could not bring up vcan0"
        echo 70 >"$out/status"
        exit 70
    fi
    # the default 212992-byte receive buffers drop frames at emulated speed
    sysctl -q -w net.core.rmem_default=4194304 net.core.rmem_max=8388608
    ip -details link show vcan0 | tee "$out/vcan0.txt"
    # the root file system is read-only: matplotlib's font cache, pytest's temporary folders
    # and every other write go to the results folder
    # TMPDIR on a tmpfs of the guest's own: pytest's capture truncates unlinked temporary
    # files, which 9p cannot do. Mounted inside the results folder, not on /tmp: the checkout
    # itself may live under the host's /tmp (a CI clone), and a tmpfs there would hide it.
    mkdir -p "$out/tmp"
    # busybox's mount, not util-linux's: that one is setuid, and where the host's files reach
    # the guest through an ordinary user's QEMU they belong to nobody, so it would run as nobody
    busybox mount -t tmpfs -o size=512m tmpfs "$out/tmp"
    # .venv again, from its own 9p share, with the guest's page and dentry caches on (cache=loose):
    # the root's share caches nothing, so every import of every process asks the host for each
    # file. Read-only and unchanged during the run, so nothing can go stale.
    tag=$(awk '$2 == "/tmp/hil-venv" { print $1 }' /proc/mounts)
    if [ -n "$tag" ] && busybox umount /tmp/hil-venv \
        && busybox mount -t 9p -o ro,version=9p2000.L,trans=virtio,access=any,msize=524288,cache=loose "$tag" /tmp/hil-venv \
        && busybox mount -o bind /tmp/hil-venv "$here/.venv"; then
        echo "guest: .venv on 9p with cache=loose"
    else
        echo "guest: .venv left on the root's uncached 9p"
    fi
    export MPLCONFIGDIR="$out/mpl" TMPDIR="$out/tmp" HOME="$out/home" PYTHONDONTWRITEBYTECODE=1 \
        NUMBA_CACHE_DIR="$out/numba" NUMBA_CPU_NAME=generic
    export HIL_VCAN_REQUIRED=1  # a skip in here is a failure: vcan0 is up by construction
    mkdir -p "$HOME"
    echo "@@pytest-start@@"
    # Two halves at once, each in a network namespace of its own with a vcan0 of its own, so
    # their runs never see each other's frames: the guest has two CPUs, which one pytest at a
    # time left partly idle (the tier 609 -> 484 s; docs/testing.md). The files that share the
    # session's lockstep run stay together, with the socket options' short tests beside them (the
    # halves then take about as long); every other file, a new one too, goes to the second.
    first=(tests/vcan/test_lockstep_on_vcan.py tests/vcan/test_faults_on_vcan.py tests/vcan/test_replay_on_vcan.py
           tests/vcan/test_socket_options_on_vcan.py)
    half "$out" a "${first[@]}" &
    pid_a=$!
    half "$out" b "${first[@]/#/--ignore=}" tests/vcan &
    pid_b=$!
    wait "$pid_a"; status_a=$?
    wait "$pid_b"; status_b=$?
    "$py" - "$out/junit.xml" "$out/junit-a.xml" "$out/junit-b.xml" <<'PYEOF'
import sys, xml.etree.ElementTree as ET
merged = ET.Element("testsuites")
for path in sys.argv[2:]:
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        print(f"guest: no test report {path} ({exc})")
        continue
    merged.extend([root] if root.tag == "testsuite" else list(root))
ET.ElementTree(merged).write(sys.argv[1], encoding="utf-8", xml_declaration=True)
PYEOF
    status=$(( status_a != 0 ? status_a : status_b ))
    echo "$status" >"$out/status"
    echo "@@pytest-end@@ status $status (halves: $status_a, $status_b)"
    exit "$status"
fi

# ---------------------------------------------------------------------------------- the host
cd "$here"
mode=run
[ "${1:-}" = "--prepare" ] && mode=prepare
if [ ! -x "$py" ]; then
    say "no $py: run ./rig first (it creates .venv)"
    summary "FAILED: no .venv"
    exit 2
fi

junit_counts() {  # "N passed, N failed, N errors, N skipped" from a junit file
    "$py" - "$1" <<'EOF'
import sys, xml.etree.ElementTree as ET
try:
    root = ET.parse(sys.argv[1]).getroot()
except (OSError, ET.ParseError) as exc:
    print(f"no test report ({exc})"); sys.exit()
suites = [root] if root.tag == "testsuite" else list(root.iter("testsuite"))
n = {k: sum(int(s.get(k, 0)) for s in suites) for k in ("tests", "failures", "errors", "skipped")}
passed = n["tests"] - n["failures"] - n["errors"] - n["skipped"]
print(f"{passed} passed, {n['failures']} failed, {n['errors']} errors, {n['skipped']} skipped")
EOF
}

vcan0_up_here() {
    [ -r /sys/class/net/vcan0/flags ] && (( $(cat /sys/class/net/vcan0/flags) & 1 ))
}

if vcan0_up_here; then
    [ "$mode" = prepare ] && { say "vcan0 is up on this host: no VM to prepare"; exit 0; }
    say "vcan0 is up on this host: running the tests here, without a VM"
    ip -details link show vcan0
    t0=$(now)
    "$py" -m pytest "${PYTEST_ARGS[@]}" tests/vcan -p no:cacheprovider
    status=$?
    secs=$(elapsed "$t0" "$(now)")
    say "tests: ${secs} s on the host's vcan0 (kernel $(uname -r))"
    if [ "$status" = 0 ]; then summary "passed on the host's vcan0 in ${secs} s"; else summary "FAILED (pytest exit $status) on the host's vcan0"; fi
    exit "$status"
fi

impossible() {
    say "$1"
    summary "skipped: no vcan0 here and no VM possible: $1"
    exit "$EXIT_IMPOSSIBLE"
}

[ "${HIL_VCAN_VM:-1}" != 0 ] || impossible "HIL_VCAN_VM=0 and vcan0 is not up"
[ "$(uname -s)" = Linux ] && [ "$(uname -m)" = x86_64 ] || impossible "the VM needs Linux on x86_64 (this is $(uname -sm))"
# a private mount namespace for udev's rules: as root, or as an ordinary user in a user namespace
# of its own (unprivileged user namespaces, Debian's default), where QEMU runs as that user
mount_ns=(unshare --mount --propagation private)
if [ "$(id -u)" != 0 ]; then
    unshare --user --map-root-user --mount true 2>/dev/null \
        || impossible "the VM needs root or unprivileged user namespaces (for a private mount namespace)"
    mount_ns=(unshare --user --map-root-user --mount --propagation private)
fi

cache="${HIL_VCAN_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/hil-vcan}"
out="${HIL_VCAN_OUT:-$here/runs/vcan}"
mkdir -p "$cache" "$out" || impossible "cannot create $cache or $out"

# ---- packages, each only when missing
debs=(qemu-system-x86 linux-image-amd64 can-utils busybox-static)
missing=()
for p in "${debs[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ "${#missing[@]}" -gt 0 ]; then
    command -v apt-get >/dev/null || impossible "missing ${missing[*]} and no apt-get to install them"
    [ "$(id -u)" = 0 ] || impossible "missing ${missing[*]}: apt-get needs root (sudo apt-get install ${missing[*]})"
    say "installing ${missing[*]} (apt-get; about 85 MB, a minute)"
    export DEBIAN_FRONTEND=noninteractive
    # update once, first, only if the lists do not know a package yet
    if ! apt-cache show "${missing[@]}" >/dev/null 2>&1; then
        apt-get update -qq >"$cache/apt.log" 2>&1 || { tail -n 20 "$cache/apt.log"; impossible "apt-get update failed (log: $cache/apt.log)"; }
    fi
    apt-get install -y -qq --no-install-recommends "${missing[@]}" >>"$cache/apt.log" 2>&1 \
        || { tail -n 20 "$cache/apt.log"; impossible "apt-get install ${missing[*]} failed (log: $cache/apt.log)"; }
fi
vng_venv="$cache/venv-vng"
if [ ! -x "$vng_venv/bin/vng" ]; then
    say "installing virtme-ng into $vng_venv (PyPI)"
    { python3 -m venv "$vng_venv" && "$vng_venv/bin/python" -m pip install -q virtme-ng; } >"$cache/pip.log" 2>&1 \
        || { tail -n 20 "$cache/pip.log"; impossible "installing virtme-ng failed (log: $cache/pip.log)"; }
fi
export PATH="$vng_venv/bin:$PATH"  # vng calls virtme-run by name

# ---- the kernel, uncompressed once: TCG spends seconds decompressing it at every boot
vmlinuz="$(ls /boot/vmlinuz-* 2>/dev/null | sort -V | tail -n 1)"
[ -n "$vmlinuz" ] || impossible "no /boot/vmlinuz-* after installing linux-image-amd64"
kver="${vmlinuz#/boot/vmlinuz-}"
[ -d "/lib/modules/$kver/kernel/drivers/net/can" ] || impossible "kernel $kver has no CAN modules in /lib/modules/$kver"
vmlinux="$cache/vmlinux-$kver"
if [ ! -s "$vmlinux" ]; then
    say "extracting $vmlinux from $vmlinuz"
    "$py" - "$vmlinuz" "$vmlinux.part" <<'EOF' || impossible "could not extract vmlinux from $vmlinuz"
import lzma, sys
image = open(sys.argv[1], "rb").read()
start = image.find(b"\xfd7zXZ\x00")  # the xz stream's magic, inside the bzImage
if start < 0:
    sys.exit(f"{sys.argv[1]}: no xz stream (another compression?)")
elf = lzma.LZMADecompressor().decompress(image[start:])
if elf[:4] != b"\x7fELF":
    sys.exit(f"{sys.argv[1]}: the xz stream is not an ELF kernel")
open(sys.argv[2], "wb").write(elf)
EOF
    mv "$vmlinux.part" "$vmlinux"
fi

# numba's compiled kernels: the guest cannot write next to the sources, and compiling them
# under TCG takes minutes. So the host compiles them here for a generic x86-64 CPU (a cache
# entry names its CPU, and QEMU's is not the host's) into a cache kept with the kernel image,
# and the guest gets a writable copy (entries name the sources by path and stamp, the same in
# the guest). Without it the guest compiles for itself, only slower.
numba_cache="$cache/numba-generic"
numba_ok=1
NUMBA_CPU_NAME=generic NUMBA_CACHE_DIR="$numba_cache" "$py" -m hil.kernels.warm 2>"$cache/numba.log" || numba_ok=""
# the checkout's own bytecode: the guest may not write it (a read-only root), so without it every
# process there compiles each module of the rig it imports, under the emulated CPU (0.6 s on
# this host for the lot, about 30 times that in the guest); where the environment says
# PYTHONDONTWRITEBYTECODE the host's passes never wrote it either
"$py" -m compileall -q -j 0 "$here/hil" "$here/plant" "$here/controllers" "$here/tests" "$here/examples" >/dev/null 2>&1 \
    || say "could not compile the checkout's bytecode: the guest compiles it in every process"
# udev with only the rule virtme-ng needs: the full rule set costs tens of seconds under TCG
rules="$cache/udev-rules"
mkdir -p "$rules"
echo 'SUBSYSTEM=="virtio-ports", KERNEL=="vport*", ATTR{name}=="?*", SYMLINK+="virtio-ports/$attr{name}"' >"$rules/99-virtio-ports.rules"

if [ "$mode" = prepare ]; then
    say "prepared: packages, virtme-ng, kernel $kver, the guest's kernels and bytecode"
    exit 0
fi

# ---- results folder (the guest's only writable place) and a matplotlib cache it can use
rm -rf "$out"/basetemp* "$out"/junit-*.xml "$out/home" "$out/mpl" "$out/status" "$out/junit.xml" "$out/kernel" "$out/vcan0.txt" "$out/tmp" "$out/numba"
mkdir -p "$out/mpl" "$out/numba"
mpl_cache="$("$py" -c 'import matplotlib; print(matplotlib.get_cachedir())' 2>/dev/null)"
[ -d "$mpl_cache" ] && cp -r "$mpl_cache/." "$out/mpl/"
if [ -n "$numba_ok" ]; then
    cp -r "$numba_cache/." "$out/numba/"
else
    say "could not compile the kernels ahead (see $cache/numba.log): the guest compiles them"
fi

budget_s="${HIL_VCAN_BUDGET_S:-2700}"  # each hil run in the VM takes about 2 min (docs/testing.md: where it goes)
timeout_s=$(( budget_s - ($(date +%s) - T_START) ))
[ "$timeout_s" -gt 60 ] || { summary "FAILED: the installs used up the ${budget_s} s budget (HIL_VCAN_BUDGET_S)"; exit 124; }
# QEMU's 9p server holds a descriptor for each file the guest has open: an ordinary user's
# default soft limit (1024) ran out in the guest's imports ("Too many open files")
ulimit -Sn "$(ulimit -Hn)" 2>/dev/null || true
say "booting $kver in a micro-VM (QEMU TCG, 2 CPUs, 2 GiB; limit ${timeout_s} s); results in $out"
t_boot=$(now)
stamp="$out/.stamps"
: >"$stamp"
: >"$out/console.log"
# timeout puts itself and QEMU (vng's child) in a process group of their own and signals all of
# it, at the limit or when it is itself signalled; a Ctrl-C or SIGTERM to this script reaches
# only this script's group, so the trap hands it on to timeout. The console goes through a FIFO,
# not a file (QEMU would overwrite its start) and not a pipeline (whose first pid is unknown).
# The mount namespace keeps the bind mount away from the host.
fifo_dir="$(mktemp -d)"
mkfifo "$fifo_dir/console"
while IFS= read -r line; do
    printf '%s\n' "$line"
    printf '%s\n' "$line" >>"$out/console.log"
    case "$line" in
        *@@guest-start@@*) echo "guest $(now)" >>"$stamp" ;;
        *@@pytest-start@@*) echo "pytest $(now)" >>"$stamp" ;;
        *@@pytest-end@@*) echo "end $(now)" >>"$stamp" ;;
    esac
done <"$fifo_dir/console" &
reader=$!
timeout --kill-after=20 "$timeout_s" "${mount_ns[@]}" sh -c '
    mount --bind "$1" /usr/lib/udev/rules.d || exit 70
    shift
    exec "$@"' sh "$rules" \
    vng --force-9p --disable-kvm --qemu-opts='-cpu max' --cpus 2 --memory 2G --user root \
        --run "$vmlinux" --rwdir="$out" --rodir=/tmp/hil-venv="$here/.venv" --exec "$here/tests/vcan/run-in-vm.sh --guest $out" \
    >"$fifo_dir/console" 2>&1 </dev/null &
vm=$!
stopped=""
# TERM whatever came: a job started with & ignores SIGINT
stop_vm() { stopped="$1"; kill -TERM "$vm" 2>/dev/null; }
for sig in INT TERM HUP; do trap "stop_vm $sig" "$sig"; done
vm_status=""
while [ -z "$vm_status" ]; do
    wait "$vm"
    code=$?
    kill -0 "$vm" 2>/dev/null || vm_status=$code  # else a trapped signal cut the wait short
done
wait "$reader"
trap - INT TERM HUP
rm -rf "$fifo_dir"
if [ -n "$stopped" ]; then
    summary "FAILED: stopped by SIG$stopped; the VM (QEMU) was stopped with it"
    [ "$stopped" = INT ] && exit 130
    exit 143
fi
t_end=$(now)
stamp_of() { awk -v k="$1" '$1 == k { print $2 }' "$stamp"; }
t_guest=$(stamp_of guest); t_pytest=$(stamp_of pytest); t_done=$(stamp_of end)
kernel="$(cat "$out/kernel" 2>/dev/null || echo '?')"
total=$(elapsed "$t_boot" "$t_end")
if [ -n "$t_guest" ]; then boot=$(elapsed "$t_boot" "$t_guest"); else boot="?"; fi
if [ -n "$t_pytest" ] && [ -n "$t_done" ]; then tests=$(elapsed "$t_pytest" "$t_done"); else tests="?"; fi
say "wall time: boot ${boot} s (vng start to the guest script), tests ${tests} s (pytest in the guest), total ${total} s"
say "guest kernel ${kernel}; vcan0 in the guest: $(head -n 1 "$out/vcan0.txt" 2>/dev/null || echo 'never up')"

if [ "$vm_status" = 124 ] || [ "$vm_status" = 137 ]; then
    summary "FAILED: the VM overran its ${timeout_s} s limit (HIL_VCAN_BUDGET_S ${budget_s} s in all); ran ${total} s"
    exit 124
fi
if [ ! -s "$out/status" ]; then
    summary "FAILED: the VM ended (vng exit $vm_status) before the tests ran; boot ${boot} s"
    exit "$EXIT_NO_TESTS_RAN"
fi
status="$(cat "$out/status")"
counts="$(junit_counts "$out/junit.xml")"
where="in the VM (kernel $kernel, boot ${boot} s, tests ${tests} s)"
if [ "$status" = 0 ]; then
    summary "passed: $counts $where"
else
    summary "FAILED (pytest exit $status): $counts $where"
fi
exit "$status"
