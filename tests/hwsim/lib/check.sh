# shellcheck shell=bash
# Host-side parsing of the guest's results channel and the assertion helpers.
# Sourced by tests/hwsim/run.sh.

PASSED=0
FAILED=0
FAILED_IN_SCENARIO=0

check_pass() {
  PASSED=$((PASSED + 1))
  echo "  ok   - $1"
}
check_fail() { # description detail
  FAILED=$((FAILED + 1))
  FAILED_IN_SCENARIO=$((FAILED_IN_SCENARIO + 1))
  echo "  FAIL - $1"
  [ -z "${2:-}" ] || printf '%s\n' "$2" | sed 's/^/         /'
}

# What the guest's kernel reported per radio (read by the scenarios' assertions).
# shellcheck disable=SC2034
declare -A RADIO_MAC RADIO_FREQ RADIO_TXPOWER

# Splits $RUN/$1.results into $RUN/$1.d/<block>.{out,err,rc,secs} and the radio table.
parse_results() {
  local s=$1 d="$RUN/$1.d" ifc mac freq txp
  rm -rf "$d"
  mkdir -p "$d"
  awk -v d="$d" '
    /^@@BEGIN / { f = d "/" $2 ".out"; printf "" > f; next }
    /^@@STDERR / { close(f); f = d "/" $2 ".err"; printf "" > f; next }
    /^@@END / {
      close(f); f = ""
      rc = $3; sub(/^rc=/, "", rc); print rc > (d "/" $2 ".rc"); close(d "/" $2 ".rc")
      secs = $4; sub(/^secs=/, "", secs); print secs > (d "/" $2 ".secs"); close(d "/" $2 ".secs")
      next
    }
    /^@@RADIO / { print $2, $3, $4, $5 > (d "/radios"); next }
    /^@@FAIL / { sub(/^@@FAIL /, ""); print > (d "/FAIL"); next }
    /^@@DONE/ { print "done" > (d "/DONE"); next }
    /^@@HELLO / { sub(/^@@HELLO /, ""); print > (d "/HELLO"); next }
    f != "" && /^\|/ { print substr($0, 2) > f; next }
    f != "" { print "unframed line in block: " $0 > (d "/FAIL") }
  ' "$RUN/$s.results"
  RADIO_MAC=()
  RADIO_FREQ=()
  RADIO_TXPOWER=()
  if [ -f "$d/radios" ]; then
    # shellcheck disable=SC2034
    while read -r ifc mac freq txp; do
      RADIO_MAC[$ifc]=${mac#mac=}
      RADIO_FREQ[$ifc]=${freq#freq=}
      RADIO_TXPOWER[$ifc]=${txp#txpower=}
    done <"$d/radios"
  fi
  if [ -f "$d/HELLO" ]; then
    check_pass "$s: guest booted ($(cat "$d/HELLO"))"
  else
    check_fail "$s: guest booted and reported on the results port" "no @@HELLO in $RUN/$s.results"
  fi
  if [ -f "$d/FAIL" ]; then
    check_fail "$s: guest setup" "$(cat "$d/FAIL")"
  fi
  if [ -f "$d/DONE" ] && [ ! -f "$d/FAIL" ]; then
    check_pass "$s: guest ran its whole plan"
  elif [ ! -f "$d/DONE" ]; then
    check_fail "$s: guest ran its whole plan" "no @@DONE: the guest died or hung (see the console log)"
  fi
}

# Prints a block's file ($2 = out|err|rc|secs) or nothing when the block is missing.
# Terminal colour codes are dropped from stderr so messages read well in CI logs.
block() {
  if [ "$2" = err ]; then
    sed 's/\x1b\[[0-9;]*m//g' "$RUN/$SCEN.d/$1.$2" 2>/dev/null || true
  else
    cat "$RUN/$SCEN.d/$1.$2" 2>/dev/null || true
  fi
}
has_block() { [ -f "$RUN/$SCEN.d/$1.rc" ]; }
# Why a block is not what was wanted: missing, or its exit status and stderr tail.
block_why() {
  if has_block "$1"; then
    printf 'rc=%s; stderr:\n%s' "$(block "$1" rc)" "$(block "$1" err | tail -"${2:-5}")"
  else
    printf "no result block '%s' from the guest" "$1"
  fi
}

# The channel number's centre frequency, MHz (2.4 and 5 GHz bands).
chan_freq() { if [ "$1" -le 14 ]; then echo $((2407 + 5 * $1)); else echo $((5000 + 5 * $1)); fi; }

# Prints a scan block as "bssid<TAB>freq<TAB>signal_dbm<TAB>ssid" rows; fails on unparsable output.
scan_rows() {
  local f="$RUN/$SCEN.d/$1.out"
  if [ "$SCANNER" = iw ]; then
    awk -F'\t' 'NF >= 3 { print tolower($1) "\t" $2 "\t" $3 "\t" $4 }' "$f"
  else
    # One JSON document per line: a Scan {bss: [...]} (the --json format), or bare Bss objects.
    jq -r '
      (if type == "object" and has("bss") then .bss[] elif type == "array" then .[] else . end)
      | [(.bssid | ascii_downcase), (.frequency_mhz | tostring), (.signal_dbm | tostring), (.ssid // "")]
      | @tsv' "$f"
  fi
}

# Asserts one scan block saw exactly the listed APs ("wlan0:5 wlan1:12", AP:TX dBm), each once, at
# its planned frequency and with signal = TX power - 50 dBm (+-1 dB), and no other BSS.
expect_scan() { # name "ap:txdbm ..."
  local name=$1 spec=$2 rows rc ap p mac want_f want_s got n f sig ssid
  if ! has_block "$name"; then
    check_fail "$name: scan ran" "no result block '$name' from the guest"
    return
  fi
  rc=$(block "$name" rc)
  if [ "$rc" != 0 ]; then
    check_fail "$name: scan exited 0 (took $(block "$name" secs)s)" "rc=$rc; stderr:
$(block "$name" err | tail -5)
stdout:
$(block "$name" out | head -5)"
    return
  fi
  if ! rows=$(scan_rows "$name" 2>&1); then
    check_fail "$name: scan output parses" "$rows
stdout was:
$(block "$name" out | head -5)"
    return
  fi
  check_pass "$name: scan exited 0 in $(block "$name" secs)s with $(printf '%s\n' "$rows" | grep -c . || true) BSS"
  local expected_macs=""
  for ap in $spec; do
    p=${ap#*:}
    ap=${ap%%:*}
    mac=${RADIO_MAC[$ap]:-}
    if [ -z "$mac" ]; then
      check_fail "$name: $ap is known" "the guest did not report $ap's MAC address"
      continue
    fi
    expected_macs="$expected_macs $mac"
    want_f=${PLAN_FREQ[$ap]}
    want_s=$((p - 50))
    got=$(printf '%s\n' "$rows" | awk -F'\t' -v m="$mac" '$1 == m')
    n=$(printf '%s\n' "$got" | grep -c . || true)
    if [ "$n" != 1 ]; then
      check_fail "$name: $ap ($mac) seen exactly once" "seen $n times; all rows:
$rows"
      continue
    fi
    IFS=$'\t' read -r _ f sig ssid <<<"$got"
    if [ "$f" = "$want_f" ] && [ "$ssid" = "${PLAN_SSID[$ap]}" ] &&
      awk -v s="$sig" -v w="$want_s" 'BEGIN { d = s - w; exit !(d <= 1 && d >= -1) }'; then
      check_pass "$name: $ap $mac '$ssid' at $f MHz, $sig dBm (TX $p dBm - 50 = $want_s)"
    else
      check_fail "$name: $ap $mac '${PLAN_SSID[$ap]}' at $want_f MHz with $want_s+-1 dBm (TX $p dBm - 50)" "got '$ssid' at $f MHz, $sig dBm"
    fi
  done
  local extra
  extra=$(printf '%s\n' "$rows" | awk -F'\t' -v want="$expected_macs" '
    BEGIN { n = split(want, w, " "); for (i = 1; i <= n; i++) ok[w[i]] = 1 }
    NF && !($1 in ok)')
  if [ -z "$extra" ]; then
    check_pass "$name: no BSS other than the expected ones"
  else
    check_fail "$name: no BSS other than the expected ones" "unexpected:
$extra"
  fi
}

# Asserts a block exited non-zero with a one-line message on stderr mentioning $3.
expect_error() { # name description needle
  local name=$1 what=$2 needle=$3 rc err
  if ! has_block "$name"; then
    check_fail "$name: $what" "no result block '$name' from the guest"
    return
  fi
  rc=$(block "$name" rc)
  err=$(block "$name" err)
  if [ "$rc" != 0 ] && [ "$rc" != 124 ] && printf '%s' "$err" | grep -q -- "$needle"; then
    check_pass "$name: $what (rc=$rc: $(printf '%s\n' "$err" | head -1))"
  else
    check_fail "$name: $what" "rc=$rc (want non-zero, not the timeout's 124), stderr (want '$needle'):
$err"
  fi
}
