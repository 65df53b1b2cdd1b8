# shellcheck shell=bash
# The scenarios: each has plan_<name> (prints the guest's step list, see guest/init.sh) and
# assert_<name> (checks the parsed results). The expectations come from the same tables the
# plans are made from, so configuration and assertion cannot drift apart.
# Sourced by tests/hwsim/run.sh.

# AP radios: iface:hw_mode:channel:ssid. Two 2.4 GHz and two 5 GHz (non-DFS in DE) channels.
SCAN_APS=(wlan0:g:1:hwsim-ap0 wlan1:g:11:hwsim-ap1 wlan2:a:36:hwsim-ap2 wlan3:a:48:hwsim-ap3)
SCAN_IF=wlan4
SCAN_RADIOS=5
# TX powers (dBm) of the two phases; the second one changes every AP to prove a new power shows.
SCAN_P1="wlan0:5 wlan1:12 wlan2:20 wlan3:0"
SCAN_P2="wlan0:17 wlan1:3 wlan2:8 wlan3:14"

declare -A PLAN_FREQ PLAN_SSID # PLAN_SSID is read by expect_scan in check.sh
# shellcheck disable=SC2034
for _ap in "${SCAN_APS[@]}"; do
  IFS=: read -r _if _mode _ch _ssid <<<"$_ap"
  PLAN_FREQ[$_if]=$(chan_freq "$_ch")
  PLAN_SSID[$_if]=$_ssid
done
ALL_FREQS=$(for _ap in "${SCAN_APS[@]}"; do echo "${PLAN_FREQ[${_ap%%:*}]}"; done | paste -sd, -)

# Prints the plan steps that bring up the radios, regdomain and APs.
plan_common() {
  local radios=$1 ap ifc mode ch ssid
  echo "radios $radios"
  echo "regdom DE"
  for ap in "${SCAN_APS[@]}"; do
    IFS=: read -r ifc mode ch ssid <<<"$ap"
    echo "ap $ifc $mode $ch $ssid"
  done
  echo "wait_aps"
}

# Prints txpower steps for "ap:dBm ..." then reports every radio as the kernel now sees it.
plan_powers() {
  local ap
  for ap in $1; do echo "txpower ${ap%%:*} ${ap#*:}"; done
  for ap in "${SCAN_APS[@]}"; do echo "radio ${ap%%:*}"; done
}

# A scan step with the configured scanner: name, then "freq list" (comma separated) or "" for all.
plan_scan_step() { # name freqs [passive]
  local name=$1 freqs=$2 passive=${3:-}
  if [ "$SCANNER" = iw ]; then
    echo "iwscan $name $SCAN_IF flush${freqs:+ freq ${freqs//,/ }}${passive:+ passive}"
  else
    echo "run $name 90 wifiloc scan --interface $SCAN_IF --json${freqs:+ --freq $freqs}${passive:+ --passive}"
  fi
}

# Asserts every result line of a scan block carries provenance $2 ($3 says why).
expect_provenance() { # name provenance why
  local prov
  has_block "$1" || return 0 # expect_scan already reported the missing block
  prov=$(block "$1" out | jq -r '.provenance // "missing"' 2>/dev/null | sort -u | paste -sd, -)
  if [ "$prov" = "$2" ]; then
    check_pass "$1: results marked provenance=$2 ($3)"
  else
    check_fail "$1: results marked provenance=$2 ($3)" "provenance: '$prov'"
  fi
}

# Asserts an unprivileged scan said once why it could not trigger, and marked its results foreign.
expect_unprivileged() {
  local name=$1 n
  has_block "$name" || return 0
  expect_provenance "$name" foreign "no CAP_NET_ADMIN: another program's results"
  n=$(block "$name" err | grep -c CAP_NET_ADMIN || true)
  if [ "$n" = 1 ]; then
    check_pass "$name: one message naming CAP_NET_ADMIN: $(block "$name" err | grep CAP_NET_ADMIN | cut -c1-150)"
  else
    check_fail "$name: exactly one stderr message naming CAP_NET_ADMIN" "found $n; stderr:
$(block "$name" err | head -10)"
  fi
}

# Asserts the human format: one line per BSS, "BSSID  MHz MHz  dBm dBm  age ms  SSID".
expect_text_scan() { # name "ap:txdbm ..."
  local name=$1 spec=$2 ap ifc p mac got lines
  if ! has_block "$name" || [ "$(block "$name" rc)" != 0 ]; then
    check_fail "$name: text scan ran" "$(block_why "$name")"
    return
  fi
  lines=$(block "$name" out | grep -c . || true)
  if [ "$lines" = "$(wc -w <<<"$spec")" ]; then
    check_pass "$name: one text line per AP ($lines)"
  else
    check_fail "$name: one text line per AP" "got $lines lines:
$(block "$name" out)"
  fi
  for ap in $spec; do
    ifc=${ap%%:*}
    p=${ap#*:}
    mac=${RADIO_MAC[$ifc]:-?}
    got=$(block "$name" out | awk -v m="$mac" '$1 == m && $3 == "MHz" && $5 == "dBm" && $7 == "ms" { print $2, $4, $8 }')
    if [ "$got" = "${PLAN_FREQ[$ifc]} $((p - 50)).00 ${PLAN_SSID[$ifc]}" ]; then
      check_pass "$name: text line for $ifc: $mac $got"
    else
      check_fail "$name: text line '$mac ${PLAN_FREQ[$ifc]} MHz $((p - 50)).00 dBm .. ms ${PLAN_SSID[$ifc]}'" "got '$got' from:
$(block "$name" out)"
    fi
  done
}

# Asserts `wifiloc record` exited 0 and wrote JSON lines (one scanner::Scan each), every scan
# holding exactly the expected APs ("ap:txdbm ...") at their frequencies and signals.
expect_recording() { # name spec
  local name=$1 spec=$2 want ap ifc p n bad
  if ! has_block "$name" || [ "$(block "$name" rc)" != 0 ]; then
    check_fail "$name: wifiloc record exited 0" "$(block_why "$name")"
    return
  fi
  want=$(for ap in $spec; do
    ifc=${ap%%:*}
    p=${ap#*:}
    printf '%s %s %s\n' "${RADIO_MAC[$ifc]:-?}" "${PLAN_FREQ[$ifc]}" "$((p - 50))"
  done | sort | paste -sd' ' -)
  n=$(block "$name-file" out | grep -c . || true)
  if [ "$n" -lt 1 ]; then
    check_fail "$name: recording has at least one scan" "$(block_why "$name-file")"
    return
  fi
  # Each line -> "mac freq dBm ..." sorted; any line that differs from the expectation is shown.
  bad=$(block "$name-file" out | jq -r '[.bss[] | "\(.bssid | ascii_downcase) \(.frequency_mhz) \(.signal_dbm | round)"] | sort | join(" ")' 2>&1 |
    awk -v w="$want" '$0 != w')
  if [ -z "$bad" ]; then
    check_pass "$name: $n recorded scans, each with exactly the $(wc -w <<<"$spec") APs at their MHz and dBm"
  else
    check_fail "$name: every recorded scan holds exactly: $want" "differing scans:
$bad"
  fi
}

# Asserts `--count 2` printed two scans, each with every AP of the scenario once.
expect_two_scans() {
  local name=$1 summary want
  want=${#SCAN_APS[@]}
  if ! has_block "$name" || [ "$(block "$name" rc)" != 0 ]; then
    check_fail "$name: --count 2 ran" "$(block_why "$name")"
    return
  fi
  summary=$(block "$name" out | jq -s -c 'group_by(.scan) | map({scan: .[0].scan, n: (map(.bssid) | unique | length), rows: length})' 2>&1) || true
  if [ "$summary" = "[{\"scan\":1,\"n\":$want,\"rows\":$want},{\"scan\":2,\"n\":$want,\"rows\":$want}]" ]; then
    check_pass "$name: --count 2 gave scans 1 and 2 with $want APs each"
  else
    check_fail "$name: --count 2 gives scans 1 and 2 with $want APs each" "got $summary"
  fi
}

plan_scan() {
  plan_common "$SCAN_RADIOS"
  plan_powers "$SCAN_P1"
  echo "radio $SCAN_IF"
  echo "up $SCAN_IF"
  plan_scan_step p1-full ""
  plan_scan_step p1-freqs "$ALL_FREQS"
  plan_powers "$SCAN_P2"
  plan_scan_step p2-freqs "$ALL_FREQS"
  plan_scan_step p2-subset "${PLAN_FREQ[wlan0]},${PLAN_FREQ[wlan2]}"
  plan_scan_step p2-passive "$ALL_FREQS" passive
  if [ "$SCANNER" = wifiloc ]; then
    # Without CAP_NET_ADMIN the trigger fails: wifiloc must fall back to the kernel's cached
    # results (the p2-passive scan just above) and mark them as another scanner's. It waits up to
    # --timeout for someone else's scan to finish before dumping the cache: keep that short.
    echo "run unpriv 60 hwsim-as-nobody wifiloc scan --interface $SCAN_IF --json --freq $ALL_FREQS --timeout 3"
    echo "run p2-text 60 wifiloc scan --interface $SCAN_IF --freq $ALL_FREQS"
    echo "run record 60 wifiloc record --interface $SCAN_IF --out /tmp/rec.jsonl --seconds 2 --freq $ALL_FREQS"
    echo "run record-file 10 cat /tmp/rec.jsonl"
    echo "run p2-count 60 wifiloc scan --interface $SCAN_IF --json --freq $ALL_FREQS --count 2"
    # EBUSY: another program's full scan (5 s) is running when wifiloc triggers; it must wait
    # for that scan and use its results. `iw ... scan trigger` returns once the kernel started it.
    echo "run busy-trigger 30 iw dev $SCAN_IF scan trigger flush"
    echo "run busy 60 wifiloc scan --interface $SCAN_IF --json --freq $ALL_FREQS"
    echo "run err-notwireless 30 wifiloc scan --interface lo --json"
    echo "run err-nosuchif 30 wifiloc scan --interface wlan9 --json"
  fi
}

assert_scan() {
  local ap ifc mode ch ssid
  for ap in "${SCAN_APS[@]}"; do
    IFS=: read -r ifc mode ch ssid <<<"$ap"
    if [ "${RADIO_FREQ[$ifc]:-}" = "${PLAN_FREQ[$ifc]}" ]; then
      check_pass "scan: AP $ifc (${RADIO_MAC[$ifc]}) up on channel $ch = ${PLAN_FREQ[$ifc]} MHz"
    else
      check_fail "scan: AP $ifc up on channel $ch = ${PLAN_FREQ[$ifc]} MHz" "guest reported freq=${RADIO_FREQ[$ifc]:-none}"
    fi
  done
  expect_scan p1-full "$SCAN_P1"
  [ "$SCANNER" = iw ] || expect_provenance p1-full triggered "our own scan"
  expect_scan p1-freqs "$SCAN_P1"
  expect_scan p2-freqs "$SCAN_P2"
  expect_scan p2-subset "$(for ap in $SCAN_P2; do case $ap in wlan0:* | wlan2:*) echo "$ap" ;; esac; done)"
  expect_scan p2-passive "$SCAN_P2"
  if [ "$SCANNER" = wifiloc ]; then
    expect_scan unpriv "$SCAN_P2"
    expect_unprivileged unpriv
    expect_text_scan p2-text "$SCAN_P2"
    expect_two_scans p2-count
    expect_recording record "$SCAN_P2"
    if [ "$(block busy-trigger rc)" = 0 ]; then
      expect_scan busy "$SCAN_P2"
      expect_provenance busy foreign "EBUSY: the competing scan's results"
    else
      check_fail "busy-trigger: iw started a competing scan" "$(block_why busy-trigger)"
    fi
    expect_error err-notwireless "scan on lo fails clearly" "lo"
    expect_error err-nosuchif "scan on a missing interface fails clearly" "wlan9"
  fi
}

# ---- daemon scenario (issue 6): the whole chain, nl80211 -> window -> solve -> publish ----
# A 12 m x 10 m room; four AP radios on the corners of a 4 m square in its middle
# (iface:hw_mode:channel:x:y, metres east and north of the room's south-west corner). The robot
# "stands" at DAEMON_POS_A, then DAEMON_POS_B, faked by setting each AP's TX power so hwsim's
# signal (TX - 50 dBm) equals the model's RSSI at that distance. All APs are on lower 5 GHz
# channels: the daemon's default method listens to that band only. The distances are chosen so
# every RSSI lies in hwsim's -50..-30 dBm range, and the room leaves margin around the APs so
# the solver's grid is not cut off near the positions.
DAEMON_APS=(wlan0:a:36:6:4 wlan1:a:40:14:4 wlan2:a:44:6:12 wlan3:a:48:14:12)
DAEMON_ROOM=("0 0" "20 0" "20 16" "0 16")
DAEMON_IF=wlan4
DAEMON_RADIOS=5
DAEMON_POS_A=${WIFILOC_HWSIM_POS_A:-8.5 6.5}
DAEMON_POS_B=${WIFILOC_HWSIM_POS_B:-11.5 9.5}
# The signal model: RSSI(d) = RSSI0 - 10 n log10(max(d, 0.5)). The map stores it on its AP nodes
# (wifiloc:model:* tags, as `map-aps` does); the values equal locate's generic fallback model
# (radiomap.rs), so a daemon that ignores the tags computes the same.
DAEMON_RSSI0=${WIFILOC_HWSIM_RSSI0:--30}
DAEMON_N=${WIFILOC_HWSIM_PATHLOSS_N:-2.0}
# The stated accuracy: a fix within this many metres of the true position passes.
DAEMON_TOLERANCE_M=${WIFILOC_HWSIM_TOLERANCE_M:-1.5}
# The daemon's scan window, s (its default). Readings older than the window count as stale.
DAEMON_WINDOW_S=${WIFILOC_HWSIM_WINDOW:-4}
# Map origin (the room's south-west corner) in WGS84; any place works.
DAEMON_LAT0=31.0
DAEMON_LON0=121.0
DAEMON_SOCKET=/run/wifiloc/wifiloc.sock

# Local metres -> "lat lon" on a sphere of WGS84's equatorial radius (cm-exact over 10 m).
xy_to_latlon() {
  awk -v x="$1" -v y="$2" -v la="$DAEMON_LAT0" -v lo="$DAEMON_LON0" 'BEGIN {
    r = 6378137; pi = atan2(0, -1)
    printf "%.9f %.9f\n", la + y / r * 180 / pi, lo + x / (r * cos(la * pi / 180)) * 180 / pi }'
}
# "lat lon" -> local "x y" metres (inverse of xy_to_latlon).
latlon_to_xy() {
  awk -v a="$1" -v b="$2" -v la="$DAEMON_LAT0" -v lo="$DAEMON_LON0" 'BEGIN {
    r = 6378137; pi = atan2(0, -1)
    printf "%.3f %.3f\n", (b - lo) * pi / 180 * r * cos(la * pi / 180), (a - la) * pi / 180 * r }'
}

# TX power (whole dBm) that makes AP at (ax, ay) look like the model's RSSI at robot (rx, ry).
model_txpower() { # ax ay rx ry
  awk -v ax="$1" -v ay="$2" -v rx="$3" -v ry="$4" -v r0="$DAEMON_RSSI0" -v n="$DAEMON_N" 'BEGIN {
    d = sqrt((ax - rx) ^ 2 + (ay - ry) ^ 2); if (d < 0.5) d = 0.5
    p = r0 - 10 * n * log(d) / log(10) + 50
    q = int(p + (p < 0 ? -0.5 : 0.5))
    if (q < 0 || q > 20) { print "out-of-range " p; exit 1 }
    print q }'
}

# "wlan0:7 wlan1:3 ..." for a robot position "x y".
daemon_powers() {
  local ap ifc mode ch x y p out=""
  for ap in "${DAEMON_APS[@]}"; do
    IFS=: read -r ifc mode ch x y <<<"$ap"
    # shellcheck disable=SC2086
    p=$(model_txpower "$x" "$y" $1) || die "daemon scenario: position ($1) needs TX power $p dBm for $ifc, outside hwsim's 0..20"
    out="$out $ifc:$p"
  done
  echo "${out# }"
}

# Writes the osmAG map template (MACs are filled in inside the guest from sysfs). $2 = none
# (default: no frequency tags), tags (each AP node gets osmAG:WIFI:Frequency:<MHz> of its
# channel, as `map-aps` writes them) or stale (tags, but the last AP's is the previous AP's
# channel, as if it had moved channel after the survey).
write_daemon_map() {
  local f=$1 freqs=${2:-none} ap ifc mode ch x y band i=0 ll fmhz prev=
  {
    echo "<?xml version='1.0' encoding='UTF-8'?>"
    echo "<osm version='0.6' generator='wifiloc tests/hwsim'>"
    for c in "${DAEMON_ROOM[@]}"; do
      i=$((i + 1))
      # shellcheck disable=SC2086
      ll=$(xy_to_latlon $c)
      echo "  <node id='-$i' visible='true' lat='${ll% *}' lon='${ll#* }' />"
    done
    i=100
    for ap in "${DAEMON_APS[@]}"; do
      IFS=: read -r ifc mode ch x y <<<"$ap"
      i=$((i + 1))
      ll=$(xy_to_latlon "$x" "$y")
      if [ "$mode" = a ]; then band=5G; else band=2.4G; fi
      echo "  <node id='-$i' visible='true' lat='${ll% *}' lon='${ll#* }'>"
      echo "    <tag k='name' v='hwsim-$ifc' />"
      echo "    <tag k='osmAG:node:type' v='AP' />"
      echo "    <tag k='osmAG:WiFi:AP:level' v='1' />"
      echo "    <tag k='osmAG:WiFi:BSSID:$band:0' v='@MAC_$ifc@' />"
      # The model the TX powers were computed with, stored the way `map-aps` stores its fit
      # (locate::model::tags), so the daemon uses it rather than whatever its fallback is.
      echo "    <tag k='wifiloc:model:rssi0' v='$DAEMON_RSSI0' />"
      echo "    <tag k='wifiloc:model:n' v='$DAEMON_N' />"
      echo "    <tag k='wifiloc:model:wall_db' v='11' />"
      echo "    <tag k='wifiloc:model:floor_db' v='25' />"
      fmhz=$(chan_freq "$ch")
      if [ "$freqs" = stale ] && [ "$ifc" = "${DAEMON_APS[-1]%%:*}" ]; then fmhz=$prev; fi
      [ "$freqs" = none ] || echo "    <tag k='osmAG:WIFI:Frequency:$fmhz' v='$fmhz' />"
      prev=$(chan_freq "$ch")
      echo "  </node>"
    done
    echo "  <way id='-1000' visible='true'>"
    for i in 1 2 3 4 1; do echo "    <nd ref='-$i' />"; done
    echo "    <tag k='indoor' v='room' />"
    echo "    <tag k='level' v='1' />"
    echo "    <tag k='name' v='hwsim-lab' />"
    echo "    <tag k='osmAG:areaType' v='room' />"
    echo "    <tag k='osmAG:type' v='area' />"
    echo "  </way>"
    echo "</osm>"
  } >"$f"
}

plan_daemon() {
  local saved=("${SCAN_APS[@]}") ap ifc mode ch x y
  SCAN_APS=()
  for ap in "${DAEMON_APS[@]}"; do
    IFS=: read -r ifc mode ch x y <<<"$ap"
    SCAN_APS+=("$ifc:$mode:$ch:hwsim-$ifc")
  done
  write_daemon_map "$RUN/files/daemon-map.osm"
  plan_common "$DAEMON_RADIOS"
  # shellcheck disable=SC2086
  plan_powers "$(daemon_powers "$DAEMON_POS_A")"
  echo "radio $DAEMON_IF"
  echo "up $DAEMON_IF"
  echo "template daemon-map.osm /tmp/map.osm"
  echo "run map-check 60 wifiloc map info /tmp/map.osm --json"
  echo "bg daemon wifiloc daemon --source nl80211 --interface $DAEMON_IF --map /tmp/map.osm --socket $DAEMON_SOCKET --window $DAEMON_WINDOW_S"
  echo "waitfile 60 $DAEMON_SOCKET daemon"
  # Phase A: fixes from the start (the window only ever held phase-A scans).
  echo "run fixes-a 120 hwsim-fixes 0 3 wifiloc watch --json"
  # shellcheck disable=SC2086
  plan_powers "$(daemon_powers "$DAEMON_POS_B")"
  # Phase B: only fixes arriving after a full window plus two (slowest, full-band) scans count.
  echo "run fixes-b 120 hwsim-fixes $((${DAEMON_WINDOW_S%.*} + 11)) 2 wifiloc watch --json"
  echo "run aps 30 wifiloc status aps --socket $DAEMON_SOCKET --json"
  echo "run status 30 wifiloc status --socket $DAEMON_SOCKET --json"
  echo "stop daemon 5"
  SCAN_APS=("${saved[@]}")
}

# Prints "x y dist status aps_used" of the last fix in a hwsim-fixes block, relative to "px py".
last_fix() { # block px py
  local line lat lon st xy used
  line=$(block "$1" out | awk -F'\t' 'NF >= 2' | tail -1 | cut -f2-)
  [ -n "$line" ] || return 1
  lat=$(jq -r '.lat // empty' <<<"$line") || return 1
  lon=$(jq -r '.lon // empty' <<<"$line") || return 1
  st=$(jq -r '.status // "?" | tostring | ascii_downcase' <<<"$line") || return 1
  used=$(jq -r '.aps_used // "?"' <<<"$line") || return 1
  [ -n "$lat" ] && [ -n "$lon" ] || return 1
  xy=$(latlon_to_xy "$lat" "$lon")
  awk -v xy="$xy" -v px="$2" -v py="$3" -v st="$st" -v u="$used" 'BEGIN {
    split(xy, a, " "); printf "%s %s %.2f %s %s\n", a[1], a[2], sqrt((a[1] - px) ^ 2 + (a[2] - py) ^ 2), st, u }'
}

# Asserts the last fix of a block is a fix within the tolerance of position "x y".
expect_fix_near() { # block "x y" label
  local name=$1 pos=$2 label=$3 got
  if ! has_block "$name"; then
    check_fail "daemon: fix at $label ($pos)" "no result block '$name' from the guest"
    return 1
  fi
  # shellcheck disable=SC2086
  if [ "$(block "$name" rc)" != 0 ] || ! got=$(last_fix "$name" $pos); then
    check_fail "daemon: fix at $label ($pos)" "rc=$(block "$name" rc); stderr:
$(block "$name" err | tail -5)
stdout:
$(block "$name" out | tail -5)"
    return 1
  fi
  read -r fx fy dist st used <<<"$got"
  if [ "$used" = "${#DAEMON_APS[@]}" ]; then
    check_pass "daemon: fix at $label used all $used APs"
  else
    check_fail "daemon: fix at $label used all ${#DAEMON_APS[@]} APs" "aps_used=$used: the window lost APs the scans saw (stale? see 'aps' and the fixes' aps_heard):
$(block "$name" out | cut -f2 | jq -c '{seq, status, reason, aps_heard, aps_used, window_scans}' 2>&1 | tail -6)"
  fi
  if [ "$st" = fix ] && awk -v d="$dist" -v t="$DAEMON_TOLERANCE_M" 'BEGIN { exit !(d <= t) }'; then
    check_pass "daemon: fix at ($fx, $fy), $dist m from $label ($pos) <= $DAEMON_TOLERANCE_M m"
  else
    check_fail "daemon: fix within $DAEMON_TOLERANCE_M m of $label ($pos)" "last fix: ($fx, $fy), $dist m away, status '$st'; fixes:
$(block "$name" out | tail -5)"
    return 1
  fi
  LAST_FIX_XY="$fx $fy"
}

# Asserts `wifiloc status aps --json` lists every AP radio once, matched to its map AP, with the
# signal its TX power gives ("wlan0:9 ..." as for expect_scan).
expect_daemon_aps() { # block powers
  local name=$1 spec=$2 ap ifc p mac got rows
  if ! has_block "$name" || [ "$(block "$name" rc)" != 0 ]; then
    check_fail "daemon: 'wifiloc status aps --json' answered" "$(block_why "$name")"
    return
  fi
  if ! rows=$(block "$name" out | jq -r '.[] | [(.bssid | ascii_downcase), (.rssi_dbm | tostring), (.map_ap.node_id // "none" | tostring)] | @tsv' 2>&1); then
    check_fail "daemon: 'wifiloc status aps --json' is a JSON list of APs" "$rows"
    return
  fi
  for ap in $spec; do
    ifc=${ap%%:*}
    p=${ap#*:}
    mac=${RADIO_MAC[$ifc]:-?}
    got=$(awk -F'\t' -v m="$mac" '$1 == m { print $2, $3 }' <<<"$rows")
    if [ -n "$got" ] && [ "${got#* }" != none ] &&
      awk -v s="${got% *}" -v w="$((p - 50))" 'BEGIN { d = s - w; exit !(d <= 1 && d >= -1) }'; then
      check_pass "daemon: window holds $ifc $mac at ${got% *} dBm, matched to map node ${got#* }"
    else
      check_fail "daemon: window holds $ifc $mac at $((p - 50))+-1 dBm, matched to its map AP" "got '${got:-nothing}'; all:
$rows"
    fi
  done
}

assert_daemon() {
  local a_xy="" moved
  if has_block map-check && [ "$(block map-check rc)" = 0 ]; then
    check_pass "daemon: generated map loads with 'wifiloc map info'"
  else
    check_fail "daemon: generated map loads with 'wifiloc map info'" "$(block_why map-check)"
  fi
  expect_fix_near fixes-a "$DAEMON_POS_A" A && a_xy=$LAST_FIX_XY
  if expect_fix_near fixes-b "$DAEMON_POS_B" B && [ -n "$a_xy" ]; then
    # The fix must move by at least half the true displacement, and after the change it must
    # be nearer B than A (the tolerance alone would accept a fix halfway between them).
    moved=$(awk -v a="$a_xy" -v b="$LAST_FIX_XY" -v pa="$DAEMON_POS_A" -v pb="$DAEMON_POS_B" 'BEGIN {
      split(a, p, " "); split(b, q, " "); split(pa, ta, " "); split(pb, tb, " ")
      printf "%.2f %.2f %.2f %.2f", sqrt((p[1] - q[1]) ^ 2 + (p[2] - q[2]) ^ 2),
        sqrt((ta[1] - tb[1]) ^ 2 + (ta[2] - tb[2]) ^ 2),
        sqrt((q[1] - tb[1]) ^ 2 + (q[2] - tb[2]) ^ 2), sqrt((q[1] - ta[1]) ^ 2 + (q[2] - ta[2]) ^ 2) }')
    read -r m truth to_b to_a <<<"$moved"
    if awk -v m="$m" -v t="$truth" -v b="$to_b" -v a="$to_a" 'BEGIN { exit !(m >= t / 2 && b < a) }'; then
      check_pass "daemon: fix moved $m m (truth $truth m) when the TX powers changed; now $to_b m from B, $to_a m from A"
    else
      check_fail "daemon: fix moves >= half of the true $truth m toward B when the TX powers change" "moved $m m; now $to_b m from B, $to_a m from A"
    fi
  fi
  expect_daemon_aps aps "$(daemon_powers "$DAEMON_POS_B")"
  local st
  if has_block status && [ "$(block status rc)" = 0 ] &&
    st=$(block status out | jq -r '"\(.state) \(.scan_failures) \(.scans) \(.fixes)"' 2>/dev/null); then
    read -r state failures scans fixes <<<"$st"
    if [ "$state" = running ] && [ "$failures" = 0 ] && [ "$scans" -gt 0 ] && [ "$fixes" -gt 0 ]; then
      check_pass "daemon: 'wifiloc status --json': running, $scans scans, 0 failures, $fixes fixes"
    else
      check_fail "daemon: 'wifiloc status --json' says running with scans, fixes and 0 scan failures" "$st"
    fi
  else
    check_fail "daemon: 'wifiloc status --json' answered with JSON" "$(block_why status)"
  fi
  if has_block daemon && [ "$(block daemon rc)" = 0 ]; then
    check_pass "daemon: exited 0 on SIGTERM after $(block daemon secs)s"
  else
    check_fail "daemon: exited 0 on SIGTERM" "$(block_why daemon 15)"
  fi
}

# ---- channels scenario: channels = "map" vs every channel, on the daemon scenario's APs ----
# Phase "all": the daemon scans every channel (the default) for a while: full-scan duration and
# scans per window. Phase "map": the daemon starts with channels = "map" on the untagged map
# (no channel known: it must scan everything and say why), is reloaded onto the tagged map
# (only the four APs' channels: duration, scans per window, accuracy at the default 4 s window),
# then onto a stale map (the last AP "moved": its tagged channel is wrong) where the periodic
# full scan must find it and add its real channel.
CHANNELS_FULL_EVERY=${WIFILOC_HWSIM_FULL_SCAN_EVERY:-40}

plan_channels() {
  local saved=("${SCAN_APS[@]}") ap ifc mode ch x y d="--source nl80211 --interface $DAEMON_IF --socket $DAEMON_SOCKET --window $DAEMON_WINDOW_S"
  SCAN_APS=()
  for ap in "${DAEMON_APS[@]}"; do
    IFS=: read -r ifc mode ch x y <<<"$ap"
    SCAN_APS+=("$ifc:$mode:$ch:hwsim-$ifc")
  done
  write_daemon_map "$RUN/files/channels-none.osm" none
  write_daemon_map "$RUN/files/channels-tags.osm" tags
  write_daemon_map "$RUN/files/channels-stale.osm" stale
  plan_common "$DAEMON_RADIOS"
  # shellcheck disable=SC2086
  plan_powers "$(daemon_powers "$DAEMON_POS_A")"
  echo "radio $DAEMON_IF"
  echo "up $DAEMON_IF"
  echo "template channels-none.osm /tmp/map.osm"
  echo "template channels-tags.osm /tmp/map-tags.osm"
  echo "template channels-stale.osm /tmp/map-stale.osm"
  echo "bg daemon-all wifiloc daemon $d --map /tmp/map.osm --channels all"
  echo "waitfile 60 $DAEMON_SOCKET daemon-all"
  # Long enough for three full scans.
  echo "run fixes-all 120 hwsim-fixes 12 2 wifiloc watch --json"
  echo "run status-all 30 wifiloc status --socket $DAEMON_SOCKET --json"
  echo "stop daemon-all 5"
  echo "bg daemon-map wifiloc daemon $d --map /tmp/map.osm --channels map --full-scan-every $CHANNELS_FULL_EVERY"
  echo "waitfile 60 $DAEMON_SOCKET daemon-map"
  echo "run status-untagged 30 wifiloc status --socket $DAEMON_SOCKET --json"
  echo "run swap-tags 10 cp /tmp/map-tags.osm /tmp/map.osm"
  echo "run reload-tags 60 wifiloc status reload --socket $DAEMON_SOCKET"
  # Fixes whose whole window lies after the reload (a full scan may still be finishing).
  echo "run fixes-map 120 hwsim-fixes $((${DAEMON_WINDOW_S%.*} + 6)) 10 wifiloc watch --json"
  echo "run status-map 30 wifiloc status --socket $DAEMON_SOCKET --json"
  echo "run status-text 30 wifiloc status --socket $DAEMON_SOCKET"
  echo "run swap-stale 10 cp /tmp/map-stale.osm /tmp/map.osm"
  echo "run reload-stale 60 wifiloc status reload --socket $DAEMON_SOCKET"
  # CHANNELS_FULL_EVERY limited scans (< 0.5 s each) and then one full scan (~5 s).
  echo "run fixes-stale 120 hwsim-fixes $((CHANNELS_FULL_EVERY / 2 + 12)) 1 wifiloc watch --json"
  echo "run status-stale 30 wifiloc status --socket $DAEMON_SOCKET --json"
  echo "run aps-stale 30 wifiloc status aps --socket $DAEMON_SOCKET --json"
  echo "stop daemon-map 5"
  SCAN_APS=("${saved[@]}")
}

# Prints a field of a status block's channels object (jq path below .channels), or "missing".
chan_field() { block "$1" out | jq -r ".channels$2 | if . == null then \"missing\" elif type == \"array\" then map(tostring) | join(\",\") else tostring end" 2>/dev/null || echo missing; }
# Mean window_scans of the fixes in a hwsim-fixes block.
mean_window_scans() { block "$1" out | cut -f2 | jq -s 'map(.window_scans) | if length > 0 then add / length else 0 end | . * 10 | round / 10' 2>/dev/null || echo 0; }

assert_channels() {
  local want_all want_stale full_s lim_s ws_all ws_map v
  want_all=$(for ap in "${DAEMON_APS[@]}"; do IFS=: read -r _ _ ch _ _ <<<"$ap"; chan_freq "$ch"; done | sort -n | paste -sd, -)
  IFS=: read -r _ _ last_ch _ _ <<<"${DAEMON_APS[-1]}"
  want_stale=$(for ap in "${DAEMON_APS[@]::${#DAEMON_APS[@]}-1}"; do IFS=: read -r _ _ ch _ _ <<<"$ap"; chan_freq "$ch"; done | sort -n | paste -sd, -)
  # Phase "all".
  if [ "$(chan_field status-all .mode)" = all ] && [ "$(chan_field status-all .all_channels)" = true ] &&
    [ "$(chan_field status-all .full_scans)" -gt 0 ] 2>/dev/null; then
    full_s=$(chan_field status-all .mean_full_scan_s)
    check_pass "channels: 'all': status shows every channel scanned, $(chan_field status-all .full_scans) full scans, mean $(printf '%.2f' "$full_s") s"
  else
    check_fail "channels: 'all': status shows mode all with completed full scans" "$(block status-all out | jq -c .channels 2>&1)"
  fi
  ws_all=$(mean_window_scans fixes-all)
  # Phase "map" on a map without channels: every channel, and the reason names the APs.
  v=$(chan_field status-untagged .reason)
  if [ "$(chan_field status-untagged .all_channels)" = true ] && grep -q "4 of 4 map APs have no known channel" <<<"$v" &&
    grep -q "hwsim-wlan0" <<<"$v"; then
    check_pass "channels: 'map' on an untagged map scans every channel and says why: ${v:0:140}..."
  else
    check_fail "channels: 'map' on an untagged map falls back to every channel with a reason" "$(block status-untagged out | jq -c .channels 2>&1)"
  fi
  if block daemon-map err | grep -q "no known channel"; then
    check_pass "channels: the fallback is logged: $(block daemon-map err | grep -m1 'no known channel' | cut -c1-160)"
  else
    check_fail "channels: the daemon logs why it scans every channel" "$(block daemon-map err | head -10)"
  fi
  # Reload onto the tagged map.
  if [ "$(block reload-tags rc)" = 0 ] && [ "$(chan_field status-map .scanning_mhz)" = "$want_all" ] &&
    [ "$(chan_field status-map .all_channels)" = false ]; then
    check_pass "channels: after reload the daemon scans only the map's channels $want_all MHz"
  else
    check_fail "channels: after reload the daemon scans only $want_all MHz" "reload rc=$(block reload-tags rc); $(block status-map out | jq -c .channels 2>&1)"
  fi
  if block daemon-map err | grep -q "scan channels map: ${want_all} MHz"; then
    check_pass "channels: the log names the new list: $(block daemon-map err | grep -m1 'scan channels map:' | sed 's/.*scan channels/scan channels/' | cut -c1-160)"
  else
    check_fail "channels: the log names the channel list after reload" "$(block daemon-map err | grep -i channel | head -5)"
  fi
  if block status-text out | grep -q "channels   map: $want_all MHz"; then
    check_pass "channels: 'wifiloc status' shows: $(block status-text out | grep -E '^  (channels|scan time)' | paste -sd'|' - | cut -c1-220)"
  else
    check_fail "channels: 'wifiloc status' text shows the channel list" "$(block status-text out)"
  fi
  lim_s=$(chan_field status-map .mean_limited_scan_s)
  ws_map=$(mean_window_scans fixes-map)
  if [ -n "${full_s:-}" ] && awk -v l="$lim_s" -v f="$full_s" 'BEGIN { exit !(l + 0 > 0 && l * 3 < f) }'; then
    check_pass "channels: a scan of the map's 4 channels takes $(printf '%.2f' "$lim_s") s vs $(printf '%.2f' "$full_s") s for every channel ($(awk -v l="$lim_s" -v f="$full_s" 'BEGIN { printf "%.1f", f / l }')x faster)"
  else
    check_fail "channels: a limited scan is at least 3x faster than a full one" "limited ${lim_s:-?} s, full ${full_s:-?} s"
  fi
  if awk -v a="$ws_all" -v m="$ws_map" 'BEGIN { exit !(m >= 3 * a && m >= 3) }'; then
    check_pass "channels: scans per ${DAEMON_WINDOW_S} s window: $ws_map with the map's channels vs $ws_all with every channel"
  else
    check_fail "channels: at least 3x the scans per window with the map's channels" "map $ws_map, all $ws_all"
  fi
  expect_fix_near fixes-map "$DAEMON_POS_A" "A (channels = map, ${DAEMON_WINDOW_S} s window)" || true
  # Stale map: the last AP's tagged channel is wrong; the periodic full scan must find it.
  local learned scanning fulls_before fulls_after
  learned=$(chan_field status-stale .learned_mhz)
  scanning=$(chan_field status-stale .scanning_mhz)
  fulls_before=$(chan_field status-map .full_scans)
  fulls_after=$(chan_field status-stale .full_scans)
  if [ "$(block reload-stale rc)" = 0 ] && [ "$learned" = "$(chan_freq "$last_ch")" ] &&
    [ "$scanning" = "$want_all" ] && [ "$fulls_after" -gt "$fulls_before" ] 2>/dev/null; then
    check_pass "channels: stale map ($want_stale): a periodic full scan (every $CHANNELS_FULL_EVERY) found the moved AP and added $learned MHz; now scanning $scanning"
  else
    check_fail "channels: the periodic full scan learns the moved AP's channel $(chan_freq "$last_ch")" "learned '$learned', scanning '$scanning', full scans $fulls_before -> $fulls_after; $(block status-stale out | jq -c .channels 2>&1)"
  fi
  if block daemon-map err | grep -q "on a channel the map does not list"; then
    check_pass "channels: the learned channel is logged: $(block daemon-map err | grep -m1 'does not list' | sed 's/.*INFO *//' | cut -c1-170)"
  else
    check_fail "channels: the daemon logs the learned channel" "$(block daemon-map err | tail -5)"
  fi
  local n
  n=$(block aps-stale out | jq 'length' 2>/dev/null || echo 0)
  if [ "$n" = "${#DAEMON_APS[@]}" ]; then
    check_pass "channels: after learning, the window holds all $n APs again"
  else
    check_fail "channels: after learning, the window holds all ${#DAEMON_APS[@]} APs" "$(block aps-stale out | head -c 600)"
  fi
  for b in daemon-all daemon-map; do
    if has_block "$b" && [ "$(block "$b" rc)" = 0 ]; then
      check_pass "channels: $b exited 0 on SIGTERM"
    else
      check_fail "channels: $b exited 0 on SIGTERM" "$(block_why "$b" 15)"
    fi
  done
  echo "  hwsim channels: full scan $(printf '%.2f' "${full_s:-0}") s, map-channel scan $(printf '%.2f' "${lim_s:-0}") s; scans per window $ws_all -> $ws_map"
}
