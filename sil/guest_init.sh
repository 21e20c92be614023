#!/bin/busybox sh
/bin/busybox mkdir -p /proc /sys /dev /host /tmp
/bin/busybox mount -t proc proc /proc
/bin/busybox mount -t sysfs sys /sys
/bin/busybox mount -t devtmpfs dev /dev
say() { echo "dobgen-guest: [$(/bin/busybox cut -d' ' -f1 /proc/uptime) s] $*"; }
say "kernel up"
for m in $(/bin/busybox cat /modules.order); do /bin/busybox insmod /mod/$m || say "insmod $m failed"; done
say "modules loaded"
/bin/busybox mount -t 9p -o trans=virtio,version=9p2000.L,msize=512000,cache=loose,ro hostroot /host || say "9p hostroot failed"
/bin/busybox mount -t 9p -o trans=virtio,version=9p2000.L,msize=512000 results /host@RESULTS@ || say "9p results failed"
/bin/busybox mount -t proc proc /host/proc
/bin/busybox mount -t sysfs sys /host/sys
/bin/busybox mount -t devtmpfs dev /host/dev
/bin/busybox mount -t tmpfs run /host/run 2>/dev/null
export PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin
say "host root mounted; running the command (its output: vm.log)"
/bin/busybox chroot /host /bin/sh @RESULTS@/vm.sh > /host@RESULTS@/vm.log 2>&1
rc=$?
echo $rc > /host@RESULTS@/vm.rc
say "command ended: exit $rc"
/bin/busybox sync
/bin/busybox poweroff -f
