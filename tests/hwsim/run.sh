#!/bin/bash
# Real-kernel test of wifiloc's nl80211 scanner (and, optionally, the daemon): boots a Debian kernel
# in qemu (TCG) with mac80211_hwsim, starts hostapd APs on some simulated radios with known TX
# powers, scans from another radio inside the guest, and asserts on the host what the scan saw.
#
# Usage: tests/hwsim/run.sh [--scenario scan|daemon|channels|all] [--scanner wifiloc|iw] [--help]
#
# Environment:
#   WIFILOC_HWSIM_CACHE       cache for downloads, the unpacked kernel and run logs
#                             (default: <repo>/target/hwsim-cache)
#   WIFILOC_HWSIM_SCENARIOS   default for --scenario (default: scan; "daemon" or "all" add the
#                             daemon end-to-end scenario of issue 6; "channels" compares
#                             channels = "map" with full scans)
#   WIFILOC_HWSIM_BIN         use this wifiloc binary instead of building one
#   WIFILOC_HWSIM_TARGET_DIR  cargo target dir for the static build (default: <repo>/target/hwsim)
#   WIFILOC_HWSIM_SKIP_APT=1  never call apt (packages must already be installed)
#   WIFILOC_HWSIM_KERNEL_DEB  boot this linux-image .deb instead of downloading linux-image-amd64
#   WIFILOC_HWSIM_TIMEOUT     hard limit for one guest boot, seconds (default 300)
#   WIFILOC_HWSIM_ACCEL       qemu accelerator (default tcg: KVM does not work on the CI VMs)
#
# Exit status: 0 when every assertion passed, 1 otherwise. The last line is
# "hwsim: N passed, M failed". Logs of the last run: $WIFILOC_HWSIM_CACHE/last-run/.
set -euo pipefail

HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
REPO=$(cd "$HERE/../.." && pwd)
CACHE=${WIFILOC_HWSIM_CACHE:-$REPO/target/hwsim-cache}
RUN="$CACHE/last-run"
T0=$(date +%s.%N)

elapsed() { awk -v a="$T0" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }'; }
log() { echo "hwsim [+$(elapsed)s] $*"; }
die() {
  echo "hwsim: ERROR: $*" >&2
  echo "hwsim: 0 passed, 1 failed"
  exit 1
}

usage() { sed -n '2,22p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; }

SCENARIOS=${WIFILOC_HWSIM_SCENARIOS:-scan}
SCANNER=wifiloc
while [ $# -gt 0 ]; do
  case "$1" in
  --scenario) SCENARIOS=${2:?--scenario needs a value}; shift 2 ;;
  --scenario=*) SCENARIOS=${1#*=}; shift ;;
  --scanner) SCANNER=${2:?--scanner needs a value}; shift 2 ;;
  --scanner=*) SCANNER=${1#*=}; shift ;;
  -h | --help) usage; exit 0 ;;
  *) echo "hwsim: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
case "$SCENARIOS" in all) SCENARIOS="scan daemon channels" ;; esac
SCENARIOS=${SCENARIOS//,/ }
for s in $SCENARIOS; do
  case "$s" in scan | daemon | channels) ;; *) echo "hwsim: unknown scenario '$s' (scan, daemon, channels, all)" >&2; exit 2 ;; esac
done
case "$SCANNER" in wifiloc | iw) ;; *) echo "hwsim: --scanner must be wifiloc or iw" >&2; exit 2 ;; esac

# shellcheck source=tests/hwsim/lib/provision.sh
. "$HERE/lib/provision.sh"
# shellcheck source=tests/hwsim/lib/initramfs.sh
. "$HERE/lib/initramfs.sh"
# shellcheck source=tests/hwsim/lib/check.sh
. "$HERE/lib/check.sh"
# shellcheck source=tests/hwsim/lib/scenarios.sh
. "$HERE/lib/scenarios.sh"

mkdir -p "$CACHE"
rm -rf "$RUN"
mkdir -p "$RUN/plans" "$RUN/files"

log "scenarios: $SCENARIOS; scanner: $SCANNER; cache: $CACHE"
provision_packages
provision_kernel
provision_wifiloc
for s in $SCENARIOS; do "plan_$s" >"$RUN/plans/$s.plan"; done
build_initramfs "$RUN/rootfs" "$RUN/initramfs.cpio.gz"
log "provisioned"

# Boots the guest once for scenario $1; console to $RUN/$1.console, results to $RUN/$1.results.
boot_guest() {
  local s=$1 accel=${WIFILOC_HWSIM_ACCEL:-tcg} limit=${WIFILOC_HWSIM_TIMEOUT:-300} t rc
  local console="$RUN/$s.console" results="$RUN/$s.results"
  : >"$results"
  log "$s: booting qemu ($accel, limit ${limit}s)"
  t=$(date +%s.%N)
  set +e
  timeout -k 10 "$limit" qemu-system-x86_64 -accel "$accel" -m 768M -smp 1 \
    -nodefaults -no-user-config -display none -no-reboot \
    -serial stdio -serial "file:$results" \
    -kernel "$VMLINUX" -initrd "$RUN/initramfs.cpio.gz" \
    -append "console=ttyS0 quiet loglevel=1 panic=-1 hwsim.scenario=$s" \
    </dev/null 2>&1 | tr -d '\r' | tee "$console" | grep --line-buffered '^hwsim-guest' | sed -u 's/^/  | /'
  rc=${PIPESTATUS[0]}
  set -e
  BOOT_SECS=$(awk -v a="$t" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }')
  log "$s: qemu exited rc=$rc after ${BOOT_SECS}s"
  if [ "$rc" = 124 ] || [ "$rc" = 137 ]; then
    check_fail "$s: guest finished within ${limit}s" "qemu was killed by the timeout"
    return 1
  elif [ "$rc" != 0 ]; then
    check_fail "$s: qemu ran and exited 0" "qemu exit status $rc (see the console log below)"
    return 1
  fi
}

for s in $SCENARIOS; do
  SCEN=$s
  # After a timeout the partial results are still judged: they show how far the guest got.
  boot_guest "$s" || true
  parse_results "$s"
  "assert_$s"
  if [ "$FAILED_IN_SCENARIO" -gt 0 ]; then
    echo "----- $s: last 60 console lines ($RUN/$s.console) -----"
    tail -60 "$RUN/$s.console" || true
    echo "----- $s: results channel ($RUN/$s.results) -----"
    tail -40 "$RUN/$s.results" || true
    echo "-----"
  fi
  FAILED_IN_SCENARIO=0
done

log "total wall time $(elapsed)s; logs in $RUN"
echo "hwsim: $PASSED passed, $FAILED failed"
[ "$FAILED" = 0 ]
