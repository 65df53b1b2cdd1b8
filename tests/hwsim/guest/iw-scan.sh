#!/bin/sh
# `iw dev IFACE scan ARGS` normalised to "bssid<TAB>freq<TAB>signal<TAB>ssid" lines: the fallback
# scanner that lets the harness be checked independently of wifiloc's own.
ifc=$1
shift
out=/tmp/iw-scan-$$.txt
iw dev "$ifc" scan "$@" >"$out" || { rc=$?; cat "$out" >&2; exit "$rc"; }
awk -F'\t' '
  /^BSS / { if (b != "") print b "\t" f "\t" s "\t" id; b = substr($0, 5, 17); f = ""; s = ""; id = "" }
  /^\tfreq: / { f = $2; sub(/^freq: /, "", f); sub(/\..*/, "", f) }
  /^\tsignal: / { s = $2; sub(/^signal: /, "", s); sub(/ dBm.*/, "", s) }
  /^\tSSID: / { id = $2; sub(/^SSID: /, "", id) }
  END { if (b != "") print b "\t" f "\t" s "\t" id }
' "$out"
