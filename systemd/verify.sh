#!/usr/bin/env bash
# Checks the systemd integration files; exit status non-zero on any problem (CI runs this).
#
#  1. `systemd-analyze verify wifiloc.service`. verify insists that ExecStart's binary exists
#     and is executable, but CI has no /usr/bin/wifiloc. So we verify a temporary copy of the
#     unit in which /usr/bin/wifiloc is replaced by the freshly built binary ($WIFILOC_BIN, else
#     target/release/wifiloc, else target/debug/wifiloc; the installed /usr/bin/wifiloc is
#     used as is). Everything else in the unit is verified unchanged. Any warning fails.
#  2. sysusers.d + tmpfiles.d snippets: applied to a scratch root (--root) and the result
#     checked (user exists, directories with the right owner and mode). Needs root for chown;
#     skipped with a message otherwise.
#  3. wifiloc.toml.example: valid TOML whose keys all exist in daemon/src/config.rs RawConfig.
#
# Installs the `systemd` package with apt-get if systemd-analyze is missing (CI containers).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/.." && pwd)"
fail=0
note() { printf 'verify.sh: %s\n' "$*"; }
bad() { printf 'verify.sh: FAIL: %s\n' "$*" >&2; fail=1; }

if ! command -v systemd-analyze >/dev/null 2>&1; then
    note "systemd-analyze not found; installing the systemd package"
    if [ "$(id -u)" -eq 0 ]; then sudo=""; else sudo="sudo"; fi
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends systemd >/dev/null
fi
note "$(systemd-analyze --version | head -n1)"

scratch="$(mktemp -d)"
trap 'rm -rf "$scratch"' EXIT

# ---- 1. the unit -------------------------------------------------------------------------
bin="${WIFILOC_BIN:-}"
if [ -z "$bin" ]; then
    for cand in /usr/bin/wifiloc "$repo/target/release/wifiloc" "$repo/target/debug/wifiloc"; do
        if [ -x "$cand" ]; then bin="$cand"; break; fi
    done
fi
# ExecStart= needs an absolute path: resolve a relative $WIFILOC_BIN against the caller's cwd.
if [ -n "$bin" ] && [ "${bin#/}" = "$bin" ] && [ -x "$bin" ]; then
    bin="$(cd "$(dirname "$bin")" && pwd)/$(basename "$bin")"
fi
if [ -z "$bin" ] || [ ! -x "$bin" ]; then
    bad "no wifiloc binary to verify ExecStart against: run 'cargo build -p wifiloc' or set WIFILOC_BIN"
else
    note "ExecStart binary for verify: $bin"
    unitdir="$scratch/units"
    mkdir -p "$unitdir"
    sed "s#/usr/bin/wifiloc#${bin}#g" "$here/wifiloc.service" >"$unitdir/wifiloc.service"
    # systemd-analyze prints problems on stderr and may still exit 0 for some; treat any
    # output as failure.
    if ! out="$(cd "$unitdir" && systemd-analyze verify --man=no "$unitdir/wifiloc.service" 2>&1)"; then
        bad "systemd-analyze verify failed:"; printf '%s\n' "$out" >&2
    elif [ -n "$out" ]; then
        bad "systemd-analyze verify reported:"; printf '%s\n' "$out" >&2
    else
        note "systemd-analyze verify wifiloc.service: OK"
    fi
    # Hardening regression guard: systemd's own exposure score (0 = locked down, 10 = none).
    # 1.5 at the time of writing; CAP_NET_ADMIN and the host network are inherent to the job.
    if systemd-analyze security --help 2>&1 | grep -q -- '--offline'; then
        if ! out="$(cd "$unitdir" && systemd-analyze security --offline=yes --threshold=25 --no-pager "$unitdir/wifiloc.service" 2>&1)"; then
            bad "systemd-analyze security: exposure above 2.5:"; printf '%s\n' "$out" | grep -E '✗|Overall' >&2
        else
            note "systemd-analyze security: $(printf '%s\n' "$out" | grep 'Overall' | sed 's/^→ //')"
        fi
    fi
fi

# ---- 2. sysusers + tmpfiles ----------------------------------------------------------------
if [ "$(id -u)" -ne 0 ]; then
    note "not root: skipping the sysusers/tmpfiles scratch-root check"
else
    root="$scratch/root"
    mkdir -p "$root/etc" "$root/usr/lib/sysusers.d" "$root/usr/lib/tmpfiles.d" "$root/tmp" "$root/var/lib"
    chmod 1777 "$root/tmp"
    cp "$here/wifiloc.sysusers" "$root/usr/lib/sysusers.d/wifiloc.conf"
    cp "$here/wifiloc.tmpfiles" "$root/usr/lib/tmpfiles.d/wifiloc.conf"
    if ! out="$(systemd-sysusers --root="$root" 2>&1)"; then
        bad "systemd-sysusers failed:"; printf '%s\n' "$out" >&2
    elif ! grep -q '^wifiloc:' "$root/etc/passwd"; then
        bad "systemd-sysusers did not create user wifiloc"
    else
        note "sysusers: user wifiloc created ($(grep '^wifiloc:' "$root/etc/passwd"))"
    fi
    if ! out="$(systemd-tmpfiles --root="$root" --create 2>&1)"; then
        bad "systemd-tmpfiles --create failed:"; printf '%s\n' "$out" >&2
    elif [ -n "$out" ]; then
        bad "systemd-tmpfiles reported:"; printf '%s\n' "$out" >&2
    fi
    uid="$(awk -F: '$1=="wifiloc"{print $3}' "$root/etc/passwd")"
    check_dir() { # path mode owner-uid
        local p="$root$1"
        if [ ! -d "$p" ]; then bad "tmpfiles did not create $1"; return; fi
        local got; got="$(stat -c '%a %u' "$p")"
        if [ "$got" != "$2 $3" ]; then bad "$1 is '$got', expected '$2 $3'"; else note "tmpfiles: $1 $got OK"; fi
    }
    check_dir /var/lib/wifiloc 750 "$uid"
    check_dir /tmp/iceoryx2 2770 "$uid"
    check_dir /tmp/iceoryx2/nodes 2770 "$uid"
    check_dir /tmp/iceoryx2/services 2770 "$uid"
    check_dir /etc/wifiloc 755 0
fi

# ---- 3. example config ---------------------------------------------------------------------
if ! command -v python3 >/dev/null 2>&1 || ! python3 -c 'import tomllib' 2>/dev/null; then
    note "python3 with tomllib not found: skipping the example config check"
else
    if out="$(python3 - "$here/wifiloc.toml.example" "$repo/daemon/src/config.rs" 2>&1 <<'PY'
import re, sys, tomllib
example, config_rs = sys.argv[1], sys.argv[2]
with open(example, "rb") as f:
    data = tomllib.load(f)
src = open(config_rs, encoding="utf-8").read()
m = re.search(r"pub struct RawConfig \{(.*?)\n\}", src, re.S)
if not m:
    sys.exit(f"cannot find `pub struct RawConfig` in {config_rs}")
keys = set(re.findall(r"pub (\w+): Option<", m.group(1)))
unknown = sorted(set(data) - keys)
if unknown:
    sys.exit(f"{example}: keys not in RawConfig: {unknown} (known: {sorted(keys)})")
print(f"{len(data)} keys, all known to RawConfig ({len(keys)} keys)")
PY
)"; then
        note "wifiloc.toml.example: $out"
    else
        bad "wifiloc.toml.example: $out"
    fi
fi

if [ "$fail" -ne 0 ]; then
    note "FAILED"
    exit 1
fi
note "all checks passed"
