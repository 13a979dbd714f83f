#!/usr/bin/env bash
# The V4L2 code against a real driver: Debian's stock kernel with the vivid
# virtual-camera driver, in a QEMU VM (TCG: no KVM needed), running
# daemon/camera/examples/vivid_check.rs on /dev/video0 (docs/CAMERA.md).
#
# Opt-in: TELEOPD_VIVID=1 (it downloads about 85 MB of Debian packages on
# the first run, and the machine the tests run on has no video devices and
# no kernel modules of its own). Nothing is installed on the system: the
# packages are fetched with `apt-get download` and unpacked with
# `dpkg-deb -x` under target/vivid-vm/ (kept for the next run).
set -euo pipefail
cd "$(dirname "$0")/../.."

if [ "${TELEOPD_VIVID:-0}" != 1 ]; then
  echo "vivid-vm: skipped (opt-in: TELEOPD_VIVID=1 scripts/vivid-vm/run.sh)"
  exit 0
fi

work="$PWD/target/vivid-vm"
debs="$work/debs"
root="$work/root"       # the unpacked packages (qemu, seabios, busybox, kmod, libraries)
kernel="$work/kernel"   # the unpacked kernel package
mkdir -p "$debs" "$root" "$kernel"
t0=$(date +%s)

# The kernel: what linux-image-amd64 depends on now.
kpkg=$(apt-cache depends linux-image-amd64 2>/dev/null | sed -n 's/^ *Depends: \(linux-image-[0-9].*\)$/\1/p' | head -1)
if [ -z "$kpkg" ]; then
  echo "vivid-vm: apt-cache knows no linux-image-amd64 (run apt-get update)" >&2
  exit 1
fi
kver=${kpkg#linux-image-}

# qemu-system-x86 and every library it needs that this system lacks, plus
# seabios (its BIOS), busybox-static (the VM's userland) and kmod (depmod).
need=(busybox-static kmod)
if ! command -v qemu-system-x86_64 >/dev/null; then
  while read -r p; do
    if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
      need+=("$p")
    fi
  done < <(apt-cache depends --recurse --no-recommends --no-suggests --no-conflicts \
             --no-breaks --no-replaces --no-enhances --no-pre-depends qemu-system-x86 seabios \
           | grep -v '^ ' | grep -v '^<' | sort -u)
fi
(
  cd "$debs"
  missing=()
  for p in "${need[@]}" "$kpkg"; do
    compgen -G "${p}_*.deb" >/dev/null || missing+=("$p")
  done
  if [ ${#missing[@]} -gt 0 ]; then
    echo "vivid-vm: downloading ${missing[*]}"
    apt-get download -q "${missing[@]}" 2>&1 | grep -v '^Get:\|unsandboxed' || true
  fi
)
if [ ! -e "$root/.unpacked" ]; then
  for p in "${need[@]}"; do dpkg-deb -x "$(ls "$debs/${p}"_*.deb | head -1)" "$root"; done
  touch "$root/.unpacked"
fi
if [ ! -e "$kernel/.unpacked-$kver" ]; then
  rm -rf "$kernel" && mkdir -p "$kernel"
  dpkg-deb -x "$(ls "$debs/${kpkg}"_*.deb | head -1)" "$kernel"
  touch "$kernel/.unpacked-$kver"
fi
export LD_LIBRARY_PATH
LD_LIBRARY_PATH=$(find "$root" -name '*.so*' -printf '%h\n' 2>/dev/null | sort -u | paste -sd:)
qemu=$(command -v qemu-system-x86_64 || echo "$root/usr/bin/qemu-system-x86_64")
bios=()
for d in "$root/usr/share/seabios" "$root/usr/share/qemu" /usr/share/seabios /usr/share/qemu; do
  [ -d "$d" ] && bios+=(-L "$d")
done

# vivid and the modules it needs, in load order.
tools="$work/tools"
mkdir -p "$tools"
ln -sf "$root/bin/kmod" "$tools/depmod"
ln -sf "$root/bin/kmod" "$tools/modprobe"
"$tools/depmod" -b "$kernel" "$kver"
mapfile -t modules < <("$tools/modprobe" -d "$kernel" -S "$kver" --show-depends vivid | awk '/^insmod/ {print $2}')
[ ${#modules[@]} -gt 0 ] || { echo "vivid-vm: no vivid module in $kpkg" >&2; exit 1; }

# The test binary (the dev profile the tests use).
cargo build -q -p teleopd-camera --example vivid_check
bin="$PWD/target/debug/examples/vivid_check"

# The initramfs: busybox, the binary and its shared libraries, the modules.
initrd="$work/initrd"
rm -rf "$initrd" && mkdir -p "$initrd"/{bin,proc,sys,dev,tmp,modules}
cp "$root/bin/busybox" "$initrd/bin/busybox"
cp "$bin" "$initrd/vivid_check"
ldd "$bin" | grep -o '/[^ ]*' | while read -r lib; do
  mkdir -p "$initrd$(dirname "$lib")"
  cp -L "$lib" "$initrd$lib"
done
: > "$initrd/modules/order"
for m in "${modules[@]}"; do
  cp "$m" "$initrd/modules/"
  basename "$m" >> "$initrd/modules/order"
done
cat > "$initrd/init" <<'EOF'
#!/bin/busybox sh
/bin/busybox --install -s /bin
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev
for m in $(cat /modules/order); do
  insmod "/modules/$m" || echo "vivid-vm: insmod $m failed"
done
i=0
while [ ! -e /dev/video0 ] && [ $i -lt 50 ]; do sleep 0.1; i=$((i + 1)); done
/vivid_check /dev/video0
echo "vivid-vm: exit=$?"
poweroff -f
EOF
chmod +x "$initrd/init"
(cd "$initrd" && find . | "$root/bin/busybox" cpio -o -H newc 2>/dev/null | gzip -1 > "$work/initrd.cpio.gz")

echo "vivid-vm: booting $kpkg under QEMU TCG ($(($(date +%s) - t0)) s of set-up)"
log="$work/vm.log"
t1=$(date +%s)
set +e
timeout 300 "$qemu" "${bios[@]}" -accel tcg,thread=multi -cpu max -smp 2 -m 1024 \
  -kernel "$kernel/boot/vmlinuz-$kver" -initrd "$work/initrd.cpio.gz" \
  -append "console=ttyS0 quiet loglevel=3 panic=-1" \
  -nographic -no-reboot -monitor none -serial stdio -display none </dev/null >"$log" 2>&1
rc=$?
set -e
grep -a 'vivid_check\|vivid-vm' "$log" || true
echo "vivid-vm: the VM ran $(($(date +%s) - t1)) s (qemu exit $rc); its console: $log"
grep -aq '^vivid_check: PASS' "$log" && grep -aq 'vivid-vm: exit=0' "$log"
