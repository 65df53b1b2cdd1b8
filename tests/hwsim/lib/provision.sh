# shellcheck shell=bash
# Host-side provisioning for the hwsim real-kernel test: Debian packages, the guest kernel
# (downloaded and unpacked, never installed), its modules and the static wifiloc binary.
# Sourced by tests/hwsim/run.sh; expects log/die/elapsed and the CACHE/REPO variables.

# Packages the host needs: qemu to boot the guest, and the user-space tools copied into it.
HWSIM_PACKAGES=(qemu-system-x86 busybox-static hostapd iw wireless-regdb kmod cpio xz-utils zstd jq)

# Installs the host packages; skips the slow `apt-get update` when everything is already there
# so reruns on a provisioned machine cost nothing.
provision_packages() {
  if [ "${WIFILOC_HWSIM_SKIP_APT:-0}" = 1 ]; then
    log "packages: WIFILOC_HWSIM_SKIP_APT=1, not touching apt"
    return 0
  fi
  local missing=() p
  for p in "${HWSIM_PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
  done
  if [ ${#missing[@]} -eq 0 ]; then
    log "packages: all ${#HWSIM_PACKAGES[@]} already installed"
    return 0
  fi
  [ "$(id -u)" = 0 ] || die "packages missing (${missing[*]}) and not root: install them or run as root"
  log "packages: installing ${missing[*]}"
  apt_update_once
  DEBIAN_FRONTEND=noninteractive timeout 900 apt-get install -y -qq --no-install-recommends \
    "${missing[@]}" >"$RUN/apt-install.log" 2>&1 ||
    { tail -20 "$RUN/apt-install.log" >&2; die "apt-get install failed (log: $RUN/apt-install.log)"; }
  log "packages: installed"
}

APT_UPDATED=0
# Refreshes the package lists at most once per run (they are needed for install and download).
apt_update_once() {
  [ "$APT_UPDATED" = 1 ] && return 0
  log "apt-get update"
  timeout 600 apt-get update -qq >"$RUN/apt-update.log" 2>&1 ||
    { tail -20 "$RUN/apt-update.log" >&2; die "apt-get update failed (log: $RUN/apt-update.log)"; }
  APT_UPDATED=1
}

# Resolves the concrete kernel package behind the linux-image-amd64 metapackage.
kernel_package_name() {
  apt-cache depends linux-image-amd64 2>/dev/null |
    awk '/Depends: linux-image-[0-9]/ { print $2; exit }'
}

# Downloads (once, into the cache) and unpacks the Debian kernel; sets KROOT, KVER, VMLINUX.
# The package is only unpacked with dpkg-deb -x: the host's /boot and module tree stay untouched.
provision_kernel() {
  local debdir="$CACHE/debs" pkg deb
  mkdir -p "$debdir"
  if [ -n "${WIFILOC_HWSIM_KERNEL_DEB:-}" ]; then
    deb=$WIFILOC_HWSIM_KERNEL_DEB
    [ -f "$deb" ] || die "WIFILOC_HWSIM_KERNEL_DEB=$deb does not exist"
  else
    pkg=$(kernel_package_name)
    if [ -z "$pkg" ]; then
      apt_update_once
      pkg=$(kernel_package_name)
    fi
    if [ -z "$pkg" ]; then
      # Offline rerun: fall back to a previously cached kernel package.
      deb=$(find "$debdir" -name 'linux-image-*-amd64_*.deb' 2>/dev/null | sort -V | tail -1)
      [ -n "$deb" ] || die "cannot resolve linux-image-amd64 (apt-cache depends found nothing) and no cached kernel in $debdir"
      log "kernel: package lists unavailable, using cached $(basename "$deb")"
    else
      deb=$(find "$debdir" -name "${pkg}_*.deb" 2>/dev/null | sort -V | tail -1)
      if [ -z "$deb" ]; then
        log "kernel: downloading $pkg"
        (cd "$debdir" && timeout 600 apt-get download -qq "$pkg") >"$RUN/apt-download.log" 2>&1 || {
          # Stale package lists (the mirror moved on to a newer kernel): refresh and re-resolve.
          apt_update_once
          pkg=$(kernel_package_name)
          [ -n "$pkg" ] || die "linux-image-amd64 has no linux-image-<version> dependency after apt-get update"
          log "kernel: downloading $pkg (after apt-get update)"
          (cd "$debdir" && timeout 600 apt-get download -qq "$pkg") >"$RUN/apt-download.log" 2>&1 ||
            { cat "$RUN/apt-download.log" >&2; die "apt-get download $pkg failed"; }
        }
        deb=$(find "$debdir" -name "${pkg}_*.deb" | sort -V | tail -1)
        [ -n "$deb" ] || die "apt-get download $pkg produced no .deb in $debdir"
      fi
    fi
  fi
  local key
  key=$(basename "$deb" .deb)
  KROOT="$CACHE/kernel/$key"
  if [ ! -f "$KROOT/.unpacked" ]; then
    log "kernel: unpacking $(basename "$deb")"
    rm -rf "$KROOT"
    mkdir -p "$KROOT"
    dpkg-deb -x "$deb" "$KROOT" || die "dpkg-deb -x $deb failed"
    touch "$KROOT/.unpacked"
  fi
  KVER=$(find "$KROOT/lib/modules" -mindepth 1 -maxdepth 1 -printf '%f\n' | sort -V | tail -1)
  [ -n "$KVER" ] || die "no lib/modules/<version> in $deb"
  local vmlinuz="$KROOT/boot/vmlinuz-$KVER"
  [ -f "$vmlinuz" ] || die "kernel image $vmlinuz missing from $deb"
  VMLINUX="$KROOT/vmlinux"
  if [ ! -s "$VMLINUX" ]; then
    extract_vmlinux "$vmlinuz" "$VMLINUX.tmp" || die "could not extract an uncompressed ELF vmlinux from $vmlinuz"
    mv "$VMLINUX.tmp" "$VMLINUX"
  fi
  log "kernel: $KVER ($(du -h "$VMLINUX" | cut -f1) vmlinux)"
}

# Finds the compressed payload inside a bzImage and decompresses it to an ELF vmlinux, which
# qemu boots directly through its PVH entry point (no real-mode setup or in-guest decompression:
# seconds saved under TCG). Tries each known compression magic at each offset it occurs at.
extract_vmlinux() {
  local img=$1 out=$2 magic tool off
  for pair in 'fd377a585a00:xz -dc' '28b52ffd:zstd -dcq' '1f8b0800:gzip -dc'; do
    magic=${pair%%:*}
    tool=${pair#*:}
    command -v "${tool%% *}" >/dev/null || continue
    # shellcheck disable=SC2013 # byte offsets: one number per line
    for off in $(LC_ALL=C grep -aobUP "$(printf '%s' "$magic" | sed 's/../\\x&/g')" "$img" 2>/dev/null | cut -d: -f1); do
      tail -c +$((off + 1)) "$img" | $tool 2>/dev/null >"$out" || true
      if [ "$(head -c4 "$out" | od -An -tx1 | tr -d ' \n')" = 7f454c46 ]; then
        return 0
      fi
    done
  done
  rm -f "$out"
  return 1
}

# Copies the kernel modules the guest needs (with their dependencies, resolved by modprobe on the
# unpacked tree) into $1/lib/modules, decompressed so busybox insmod can load them; writes the
# load order to $1/etc/hwsim-modules.
stage_modules() {
  local root=$1 ko f base
  if [ ! -f "$KROOT/.depmod" ]; then
    depmod -b "$KROOT" "$KVER" || die "depmod on $KROOT failed"
    touch "$KROOT/.depmod"
  fi
  mkdir -p "$root/lib/modules" "$root/etc"
  : >"$root/etc/hwsim-modules"
  # --show-depends lists every dependency before the module that needs it: that is the load order.
  for ko in $(modprobe -d "$KROOT" -S "$KVER" --show-depends mac80211_hwsim | awk '$1 == "insmod" { print $2 }'); do
    f=$ko
    [ -f "$f" ] || f="$KROOT/${ko#/}"
    [ -f "$f" ] || die "module file $ko listed by modprobe not found"
    base=$(basename "$f")
    case "$f" in
      *.xz) base=${base%.xz}; xz -dc "$f" >"$root/lib/modules/$base" ;;
      *.zst) base=${base%.zst}; zstd -dcq "$f" >"$root/lib/modules/$base" ;;
      *.gz) base=${base%.gz}; gzip -dc "$f" >"$root/lib/modules/$base" ;;
      *) cp "$f" "$root/lib/modules/$base" ;;
    esac
    echo "${base%.ko}" >>"$root/etc/hwsim-modules"
  done
  grep -qx mac80211_hwsim "$root/etc/hwsim-modules" || die "mac80211_hwsim.ko not found in $KVER"
}

# Builds (or reuses) the statically linked wifiloc binary in its own target dir, so the test does
# not fight the shared dev target over RUSTFLAGS. Sets WIFILOC_BIN.
provision_wifiloc() {
  if [ -n "${WIFILOC_HWSIM_BIN:-}" ]; then
    WIFILOC_BIN=$WIFILOC_HWSIM_BIN
    [ -x "$WIFILOC_BIN" ] || die "WIFILOC_HWSIM_BIN=$WIFILOC_BIN is not an executable"
  else
    local tdir=${WIFILOC_HWSIM_TARGET_DIR:-$REPO/target/hwsim}
    log "wifiloc: cargo build --release (static, target dir $tdir)"
    (cd "$REPO" && CARGO_TARGET_DIR="$tdir" RUSTFLAGS='-C target-feature=+crt-static' \
      timeout 3600 cargo build --release -p wifiloc --target x86_64-unknown-linux-gnu) \
      >"$RUN/cargo-build.log" 2>&1 ||
      { tail -40 "$RUN/cargo-build.log" >&2; die "static release build of wifiloc failed (log: $RUN/cargo-build.log)"; }
    WIFILOC_BIN="$tdir/x86_64-unknown-linux-gnu/release/wifiloc"
  fi
  # A dynamically linked binary works too (stage_binary copies its libraries); say so.
  case "$(ldd "$WIFILOC_BIN" 2>&1 || true)" in
  *'not a dynamic'* | *statically*) ;;
  *) log "wifiloc: $WIFILOC_BIN is dynamically linked; its libraries are copied into the guest" ;;
  esac
  log "wifiloc: $WIFILOC_BIN ($(du -h "$WIFILOC_BIN" | cut -f1))"
}
