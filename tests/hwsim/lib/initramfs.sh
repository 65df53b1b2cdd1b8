# shellcheck shell=bash
# Builds the guest initramfs: busybox, hostapd, iw, the regulatory database, the hwsim modules,
# the wifiloc binary, the guest scripts and one plan file per scenario.
# Sourced by tests/hwsim/run.sh.

# Copies an executable (without debug info, to keep the initramfs small) and every shared
# library ldd says it needs into the guest root $1.
stage_binary() {
  local root=$1 bin=$2 dest=$3 lib
  install -D -m 0755 "$bin" "$root$dest"
  if command -v strip >/dev/null; then strip --strip-debug "$root$dest" || die "strip $bin failed"; fi
  for lib in $(ldd "$bin" 2>/dev/null | grep -o '/[^ ]*\.so[^ ]*' | sort -u); do
    [ -e "$root$lib" ] && continue
    mkdir -p "$root$(dirname "$lib")"
    cp -L "$lib" "$root$lib"
  done
}

# Assembles the root tree in $1 and packs it to the gzip'd newc archive $2.
build_initramfs() {
  local root=$1 out=$2 bb a
  rm -rf "$root"
  mkdir -p "$root"/{bin,sbin,usr/bin,usr/sbin,lib/firmware,proc,sys,dev,run,tmp,etc/hwsim,var/run}
  bb=$(command -v busybox) || die "busybox not found (package busybox-static)"
  case "$(ldd "$bb" 2>&1 || true)" in
  *'not a dynamic'* | *statically*) ;;
  *) die "$bb is not static (install busybox-static)" ;;
  esac
  cp "$bb" "$root/bin/busybox"
  for a in $("$bb" --list); do
    [ -e "$root/bin/$a" ] || ln -s busybox "$root/bin/$a"
  done
  stage_binary "$root" "$(command -v hostapd || echo /usr/sbin/hostapd)" /usr/sbin/hostapd
  stage_binary "$root" "$(command -v iw || echo /usr/sbin/iw)" /usr/sbin/iw
  stage_binary "$root" "$WIFILOC_BIN" /usr/bin/wifiloc
  # The kernel verifies regulatory.db against its built-in key; without it 5 GHz stays disabled.
  local f
  for f in regulatory.db regulatory.db.p7s; do
    [ -e "/lib/firmware/$f" ] || die "/lib/firmware/$f missing (package wireless-regdb)"
    cp -L "/lib/firmware/$f" "$root/lib/firmware/$f"
  done
  stage_modules "$root"
  printf 'root:x:0:0:root:/:/bin/sh\nnobody:x:65534:65534:nobody:/:/bin/false\n' >"$root/etc/passwd"
  printf 'root:x:0:\nnogroup:x:65534:\n' >"$root/etc/group"
  install -m 0755 "$HERE/guest/init.sh" "$root/init"
  install -m 0755 "$HERE/guest/iw-scan.sh" "$root/usr/bin/hwsim-iw-scan"
  install -m 0755 "$HERE/guest/fixes.sh" "$root/usr/bin/hwsim-fixes"
  install -m 0755 "$HERE/guest/as-nobody.sh" "$root/usr/bin/hwsim-as-nobody"
  cp "$RUN"/plans/*.plan "$root/etc/hwsim/"
  [ -d "$RUN/files" ] && cp -r "$RUN/files" "$root/etc/hwsim/files"
  (cd "$root" && find . | LC_ALL=C sort | cpio -o -H newc --quiet | gzip -1 >"$out") ||
    die "packing the initramfs failed"
  log "initramfs: $(du -h "$out" | cut -f1)"
}
