#!/bin/sh
# hwsim-fixes SETTLE COUNT CMD...: runs CMD (e.g. `wifiloc watch --json`), prefixes each output
# line with the guest uptime at which it arrived, and stops once COUNT lines arrived at least
# SETTLE seconds after the start. Lets the host judge only fixes whose whole scan window lies
# after a TX power change, without a fixed sleep: the caller's `timeout` bounds the wait.
settle=$1
count=$2
shift 2
after=$(awk -v s="$settle" '{ printf "%.2f", $1 + s }' /proc/uptime)
fifo=/tmp/hwsim-fixes-$$.fifo
mkfifo "$fifo" || exit 2
"$@" >"$fifo" &
pid=$!
n=0
while IFS= read -r line; do
  t=$(cut -d' ' -f1 /proc/uptime)
  printf '%s\t%s\n' "$t" "$line"
  if awk -v t="$t" -v a="$after" 'BEGIN { exit !(t >= a) }'; then
    n=$((n + 1))
    [ "$n" -ge "$count" ] && break
  fi
done <"$fifo"
kill "$pid" 2>/dev/null
wait "$pid"
rc=$?
rm -f "$fifo"
if [ "$n" -lt "$count" ]; then
  echo "hwsim-fixes: '$*' ended (rc=$rc) after $n of $count lines past the ${settle}s settle time" >&2
  exit 1
fi
exit 0
