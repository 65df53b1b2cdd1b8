#!/bin/sh
# PID 1 of the hwsim test guest (busybox sh). It loads the wireless stack, then executes the plan
# file the host wrote for the scenario named on the kernel command line (hwsim.scenario=NAME),
# one step per line. Progress goes to the console (ttyS0); results go to a second serial port
# (ttyS1) that carries nothing else, framed as @@BEGIN/@@END blocks the host parses.
# Every wait is a bounded poll for a condition, never a fixed sleep.

export PATH=/bin:/sbin:/usr/bin:/usr/sbin
export NO_COLOR=1 HOME=/root
mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs devtmpfs /dev
mkdir -p /dev/shm /tmp /run /var/run /root
mount -t tmpfs tmpfs /dev/shm
mount -t tmpfs tmpfs /tmp
mount -t tmpfs tmpfs /run
# Keep kernel chatter off the console so our progress lines stay readable.
echo 1 >/proc/sys/kernel/printk

now() { cut -d' ' -f1 /proc/uptime; }
say() { echo "hwsim-guest [$(now)s] $*"; }

# Results channel: the second UART, raw so bytes arrive as written.
if [ -c /dev/ttyS1 ] && stty -F /dev/ttyS1 raw -echo 2>/dev/null; then
  exec 3>/dev/ttyS1
else
  say "WARNING: no /dev/ttyS1, results go to the console"
  exec 3>&1
fi
emit() { echo "$*" >&3; }

finish() {
  emit "@@DONE"
  exec 3>&- # closing a serial tty waits until its output has drained
  say "powering off"
  poweroff -f
}
fail() {
  say "FAIL: $*"
  emit "@@FAIL $*"
  for f in /tmp/hostapd-*.log; do
    [ -f "$f" ] && { echo "--- $f"; tail -20 "$f"; }
  done
  # Background processes (the daemon): their stderr usually says why a wait failed.
  for f in /run/bg-*.pid; do
    [ -f "$f" ] || continue
    n=${f#/run/bg-}
    n=${n%.pid}
    echo "--- $n (pid $(cat "$f")) stderr"
    tail -20 "/tmp/out/$n.err"
  done
  dmesg | tail -20
  finish
}

# Polls `sh -c COND` every 0.1 s, giving up after SECS*10 tries (a little over SECS seconds).
wait_for() {
  secs=$1
  shift
  n=$((secs * 10))
  while [ "$n" -gt 0 ]; do
    sh -c "$*" >/dev/null 2>&1 && return 0
    sleep 0.1
    n=$((n - 1))
  done
  return 1
}

# Sends a captured command's output to the host as one block; every data line gets a "|" prefix
# so no output can be mistaken for a frame line.
emit_block() { # name rc secs
  emit "@@BEGIN $1"
  awk '{ print "|" $0 }' "/tmp/out/$1.out" >&3
  emit "@@STDERR $1"
  awk '{ print "|" $0 }' "/tmp/out/$1.err" >&3
  emit "@@END $1 rc=$2 secs=$3"
}

# Runs a command with a time limit, capturing stdout/stderr, and reports it as a block.
run_step() { # name timeout cmd...
  name=$1
  limit=$2
  shift 2
  t0=$(now)
  timeout "$limit" "$@" >"/tmp/out/$name.out" 2>"/tmp/out/$name.err" </dev/null
  rc=$?
  secs=$(awk -v a="$t0" -v b="$(now)" 'BEGIN { printf "%.2f", b - a }')
  say "$name: rc=$rc in ${secs}s"
  emit_block "$name" "$rc" "$secs"
}

APS=""
load_stack() { # radios
  # shellcheck disable=SC2013 # module names: one word per line
  for m in $(cat /etc/hwsim-modules); do
    [ "$m" = mac80211_hwsim ] && continue
    insmod "/lib/modules/$m.ko" || fail "insmod $m failed"
  done
  insmod /lib/modules/mac80211_hwsim.ko radios="$1" || fail "insmod mac80211_hwsim radios=$1 failed"
  last=$(($1 - 1))
  wait_for 20 "[ -e /sys/class/net/wlan$last ]" || fail "wlan$last did not appear within 20 s of loading mac80211_hwsim"
  say "modules: $(cut -d' ' -f1 /proc/modules | tr '\n' ' ')"
}

start_ap() { # iface hw_mode channel ssid
  cat >"/tmp/hostapd-$1.conf" <<EOF
interface=$1
driver=nl80211
ssid=$4
hw_mode=$2
channel=$3
country_code=DE
ieee80211d=1
ieee80211n=1
wmm_enabled=1
beacon_int=100
EOF
  : >"/tmp/hostapd-$1.log"
  hostapd -B -P "/run/hostapd-$1.pid" -f "/tmp/hostapd-$1.log" "/tmp/hostapd-$1.conf" ||
    fail "hostapd on $1 did not start"
  APS="$APS $1"
}

wait_aps() {
  for a in $APS; do
    wait_for 60 "grep -q -e AP-ENABLED -e AP-DISABLED -e 'interface state .*->DISABLED' /tmp/hostapd-$a.log" ||
      fail "hostapd on $a not enabled within 60 s"
    grep -q AP-ENABLED "/tmp/hostapd-$a.log" || fail "hostapd on $a was disabled"
  done
  say "APs enabled:$APS"
}

set_txpower() { # iface dBm
  iw dev "$1" set txpower fixed "$(($2 * 100))" || fail "iw dev $1 set txpower fixed $(($2 * 100)) failed"
  wait_for 5 "iw dev $1 info | grep -q 'txpower $2.00 dBm'" ||
    fail "$1 txpower did not become $2 dBm: $(iw dev "$1" info | grep txpower)"
}

report_radio() { # iface: MAC, frequency and TX power as the guest's kernel sees them
  mac=$(cat "/sys/class/net/$1/address")
  freq=$(iw dev "$1" info | awk '/channel/ { sub(/^\(/, "", $3); print $3; exit }')
  txp=$(iw dev "$1" info | awk '/txpower/ { print $2; exit }')
  emit "@@RADIO $1 mac=$mac freq=${freq:-none} txpower=${txp:-none}"
}

scenario=$(tr ' ' '\n' </proc/cmdline | sed -n 's/^hwsim\.scenario=//p')
plan="/etc/hwsim/$scenario.plan"
say "kernel $(uname -r), scenario '$scenario'"
emit "@@HELLO kernel=$(uname -r) scenario=$scenario"
[ -f "$plan" ] || fail "no plan $plan for scenario '$scenario'"
mkdir -p /tmp/out
ip link set lo up

# The plan: one step per line, fields separated by spaces (no quoting needed by design, so the
# unquoted $a3 $a4 $rest below split into a command's words on purpose).
# shellcheck disable=SC2086
# The plan is read on fd 4 so no step can swallow it through stdin.
while read -r cmd a1 a2 a3 a4 rest <&4; do
  case "$cmd" in
  '' | '#'*) continue ;;
  esac
  case "$cmd" in
  radios) load_stack "$a1" ;;
  regdom)
    iw reg set "$a1" || fail "iw reg set $a1 failed"
    wait_for 20 "iw reg get | grep -q 'country $a1'" || fail "regulatory domain did not become $a1 within 20 s"
    say "regdom $a1"
    ;;
  ap) start_ap "$a1" "$a2" "$a3" "$a4" ;;
  wait_aps) wait_aps ;;
  txpower) set_txpower "$a1" "$a2" ;;
  radio) report_radio "$a1" ;;
  up)
    ip link set "$a1" up || fail "ip link set $a1 up failed"
    ;;
  # template SRC DST: copies a host-written file, replacing @MAC_<iface>@ by that radio's MAC
  template)
    sedargs=""
    for n in /sys/class/net/*; do
      sedargs="$sedargs -e s/@MAC_${n##*/}@/$(cat "$n/address")/g"
    done
    sed $sedargs "/etc/hwsim/files/$a1" >"$a2" || fail "template $a1 failed"
    grep -q '@MAC_' "$a2" && fail "template $a1: unresolved $(grep -o '@MAC_[^@]*@' "$a2" | head -1)"
    ;;
  say) say "$a1 $a2 $a3 $a4 $rest" ;;
  # run NAME TIMEOUT CMD...: a captured, time-limited command reported as a block
  run) run_step "$a1" "$a2" $a3 $a4 $rest ;;
  # iwscan NAME IFACE [iw args]: the iw fallback scanner, normalised
  iwscan) run_step "$a1" 60 hwsim-iw-scan "$a2" $a3 $a4 $rest ;;
  # bg NAME CMD...: a background process (the daemon), its output kept for `stop`
  bg)
    sh -c "exec $a2 $a3 $a4 $rest" >"/tmp/out/$a1.out" 2>"/tmp/out/$a1.err" </dev/null &
    echo $! >"/run/bg-$a1.pid"
    say "started $a1 (pid $!)"
    ;;
  # waitfile SECS PATH [BG]: until a file (e.g. a socket) exists; gives up at once if the
  # background process BG that should create it has exited
  waitfile)
    if [ -n "$a3" ]; then
      pid=$(cat "/run/bg-$a3.pid")
      wait_for "$a1" "[ -e $a2 ] || ! kill -0 $pid" || fail "$a2 did not appear within $a1 s"
      [ -e "$a2" ] || fail "$a3 exited before creating $a2"
    else
      wait_for "$a1" "[ -e $a2 ]" || fail "$a2 did not appear within $a1 s"
    fi
    ;;
  # stop NAME SECS: SIGTERM, wait for exit, report exit status and output
  stop)
    pid=$(cat "/run/bg-$a1.pid")
    t0=$(now)
    if kill -0 "$pid" 2>/dev/null; then
      kill -TERM "$pid"
      wait_for "$a2" "! kill -0 $pid" || { kill -KILL "$pid"; say "$a1 ignored SIGTERM for $a2 s"; }
      wait "$pid"
      rc=$?
    else
      wait "$pid"
      rc=$?
      say "$a1 had already exited (rc=$rc)"
      rc="exited-early:$rc"
    fi
    emit_block "$a1" "$rc" "$(awk -v a="$t0" -v b="$(now)" 'BEGIN { printf "%.2f", b - a }')"
    ;;
  *) fail "unknown plan step '$cmd'" ;;
  esac
done 4<"$plan"

say "plan complete"
finish
