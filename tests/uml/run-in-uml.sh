#!/bin/bash
# run-in-uml.sh CMD [ARGS...]
#
# Runs CMD inside a throwaway User-Mode-Linux guest (Debian's user-mode-linux kernel: a real
# Linux kernel with the in-kernel CAN stack, running as an ordinary process) with vcan0 up, so
# real SocketCAN can be tested on a host kernel without AF_CAN. The guest's root is the host's
# / (hostfs, read-only) under a tmpfs overlay: it sees the same files (repository, .venv) and
# everything it writes is thrown away. CMD runs as root in the caller's working directory and
# environment; its stdout and stderr are streamed back separately and the exit status is CMD's
# (124: timed out, 125: the guest gave no status, 2: usage or host tools missing).
#
# Adapted from the reference runner in /work/shared/tools (docs in /work/shared/vcan-uml.md) so
# the project's tests depend only on this file. Needs user-mode-linux and kmod (on the host:
# the guest runs the host's insmod/modprobe); tests/uml/ensure-uml.sh installs them.
#
# Knobs (environment):
#   WHEELASSIST_UML_IFACES="vcan0 ..."  vcan interfaces to create and bring up ("" for none)
#   WHEELASSIST_UML_RW="dir ..."        host dirs mounted read-write at the same path
#   WHEELASSIST_UML_SYSTEMD=1           boot systemd as PID 1 and run CMD as a service
#   WHEELASSIST_UML_TIMEOUT=900         seconds before the guest is killed (status 124)
#   WHEELASSIST_UML_MEM=1G              guest memory (sparse: only touched pages are used)
#   WHEELASSIST_UML_DEBUG=1             kernel console to stderr
#   WHEELASSIST_UML_KEEP=1              keep the run directory (console.log, argv, env)
PATH="${PATH:+$PATH:}/usr/sbin:/usr/bin:/sbin:/bin"
SELF=$(readlink -f "${BASH_SOURCE[0]}")

# ---- guest stage 2: in the overlay root; bring up vcan, run CMD ------------------------------
if [ "${1:-}" = --stage2 ]; then
  RUN=$2
  export PATH=/usr/sbin:/usr/bin:/sbin:/bin
  hostname wheelassist-uml
  ip link set lo up
  modprobe -a can can_raw can_bcm vcan || echo "run-in-uml guest: modprobe failed" >&2
  for i in $(cat "$RUN/ifaces"); do ip link add dev "$i" type vcan && ip link set "$i" up; done
  stty -F /dev/tty1 raw -echo
  stty -F /dev/tty2 raw -echo
  # Host side a terminal? Give CMD the tty; otherwise a pipe, so isatty() is false as it is
  # on the host.
  p1='' p2=''
  if [ -e "$RUN/tty1" ]; then exec 3>/dev/tty1; else exec 3> >(exec cat >/dev/tty1); p1=$!; fi
  if [ -e "$RUN/tty2" ]; then exec 4>/dev/tty2; else exec 4> >(exec cat >/dev/tty2); p2=$!; fi
  (
    while IFS= read -r -d '' kv; do
      # Host-session and host-systemd variables would mislead the guest (a NOTIFY_SOCKET that
      # does not exist there, the host's watchdog settings).
      case "${kv%%=*}" in
        PWD | OLDPWD | SHLVL | _ | HOSTNAME | INVOCATION_ID | JOURNAL_STREAM | NOTIFY_SOCKET | \
          WATCHDOG_USEC | WATCHDOG_PID | LISTEN_FDS | LISTEN_PID | LISTEN_FDNAMES | MANAGERPID | \
          SYSTEMD_EXEC_PID) continue ;;
      esac
      export "$kv" 2>/dev/null
    done <"$RUN/env"
    cd "$(cat "$RUN/cwd")" || exit 126
    mapfile -d '' args <"$RUN/argv"
    exec "${args[@]}"
  ) </dev/null >&3 2>&4 3>&- 4>&-
  rc=$?
  exec 3>&- 4>&-
  # shellcheck disable=SC2086  # p1/p2 are empty or one pid each
  wait $p1 $p2 2>/dev/null
  echo $rc >"$RUN/status"
  sync
  [ -e "$RUN/systemd" ] && exit 0 # the unit's SuccessAction powers off
  echo o >/proc/sysrq-trigger
  sleep 9
  exit 1
fi

# ---- guest PID 1 (init=this script; the kernel passes wheelassist_uml_run=... as env) -------
if [ $$ = 1 ] && [ -n "${wheelassist_uml_run:-}" ]; then
  RUN=$wheelassist_uml_run
  export PATH=/usr/sbin:/usr/bin:/sbin:/bin
  die() {
    echo "run-in-uml guest: $*" >&2
    echo o >/proc/sysrq-trigger
    sleep 9
    exit 1
  }
  mount -t proc proc /proc
  mount -t tmpfs tmpfs /run
  insmod "/usr/lib/uml/modules/$(uname -r)/kernel/fs/overlayfs/overlay.ko" || die "insmod overlay"
  mkdir -p /run/o/lower /run/o/u /run/o/w /run/o/r
  mount -t hostfs -o ro,/ none /run/o/lower || die "hostfs /"
  mount -t overlay -o lowerdir=/run/o/lower,upperdir=/run/o/u,workdir=/run/o/w ovl /run/o/r ||
    die overlay
  R=/run/o/r
  mount -t hostfs -o "$RUN" none "$R$RUN" || die "hostfs $RUN"
  while read -r d; do mount -t hostfs -o "$d" none "$R$d" || die "hostfs $d"; done <"$RUN/rwdirs"
  mkdir -p $R/lib/modules
  mount --bind /usr/lib/uml/modules $R/lib/modules
  if [ -e "$RUN/systemd" ]; then
    # Keep systemd-tmpfiles from emptying /tmp: the run directory and the caller's files
    # (pytest's tmp_path) live there.
    mkdir -p $R/etc/tmpfiles.d
    echo 'd /tmp 1777 root root -' >$R/etc/tmpfiles.d/tmp.conf
    # Units a throwaway headless test guest does not need; each costs about half a second of
    # the guest's one slow CPU. Journald, tmpfiles and sysusers stay: services depend on them.
    for u in modprobe@configfs.service modprobe@dm_mod.service modprobe@drm.service \
      modprobe@efi_pstore.service modprobe@fuse.service modprobe@loop.service \
      kmod-static-nodes.service systemd-modules-load.service systemd-remount-fs.service \
      systemd-binfmt.service proc-sys-fs-binfmt_misc.automount proc-sys-fs-binfmt_misc.mount \
      sys-kernel-config.mount sys-fs-fuse-connections.mount sys-kernel-debug.mount \
      sys-kernel-tracing.mount dev-hugepages.mount dev-mqueue.mount systemd-sysctl.service \
      systemd-journal-flush.service systemd-update-utmp.service systemd-random-seed.service \
      systemd-pstore.service systemd-timesyncd.service e2scrub_reap.service; do
      ln -sf /dev/null "$R/etc/systemd/system/$u"
    done
    # Generators (fstab, getty, sysv, the host's own) only slow the boot of such a guest.
    mkdir -p $R/etc/systemd/system-generators
    for g in $R/lib/systemd/system-generators/*; do
      ln -sf /dev/null "$R/etc/systemd/system-generators/${g##*/}"
    done
    # Type=simple, not oneshot: the boot job then completes once the command has started, so
    # the command itself can wait for it (systemctl is-system-running --wait).
    cat >$R/etc/systemd/system/wheelassist-uml.service <<UNIT
[Unit]
Description=run-in-uml command
SuccessAction=poweroff-force
FailureAction=poweroff-force
[Service]
Type=simple
StandardOutput=journal+console
ExecStart=/bin/bash $SELF --stage2 $RUN
UNIT
    # The guest runs no udev (these hosts do not even have it): a read-only /sys tells systemd
    # so, as in a container. It then refuses device units at once instead of waiting 90 s for
    # them, and networkd does not wait for udev to initialise links.
    mount -t sysfs -o ro sysfs $R/sys
    umount /proc
    cd $R || die "cd $R"
    mount --move . /
    exec chroot . /lib/systemd/systemd systemd.unit=wheelassist-uml.service
  fi
  mount -t proc proc $R/proc
  mount -t sysfs sysfs $R/sys
  mount -t devtmpfs dev $R/dev
  mkdir -p $R/dev/pts $R/dev/shm
  mount -t devpts devpts $R/dev/pts
  mount -t tmpfs tmpfs $R/dev/shm
  ln -s /proc/self/fd $R/dev/fd
  mount -t tmpfs tmpfs $R/run
  exec chroot $R /bin/bash "$SELF" --stage2 "$RUN"
fi

# ---- host -----------------------------------------------------------------------------------
set -euo pipefail
export PATH
[ $# -ge 1 ] || {
  echo "usage: $0 CMD [ARGS...]" >&2
  exit 2
}
for tool in linux.uml insmod modprobe; do
  command -v $tool >/dev/null || {
    echo "run-in-uml: $tool missing: run 'bash tests/uml/ensure-uml.sh'" \
      "(apt-get install user-mode-linux kmod)" >&2
    exit 2
  }
done
case "${WHEELASSIST_UML_TIMEOUT:-900}" in '' | *[!0-9]*)
  echo "run-in-uml: WHEELASSIST_UML_TIMEOUT must be whole seconds" >&2
  exit 2
  ;;
esac
RUNS=${WHEELASSIST_UML_RUNS:-/tmp/wheelassist-uml}
mkdir -p "$RUNS"
RUN=$(mktemp -d "$RUNS/r.XXXXXX")
case "$RUN" in *[[:space:],]*)
  echo "run-in-uml: run directory '$RUN' must not contain spaces or commas" >&2
  exit 2
  ;;
esac
[ -n "${WHEELASSIST_UML_KEEP:-}" ] || trap 'rm -rf "$RUN"' EXIT
# The guest boots this script as init from the run directory: the kernel command line cannot
# carry a path with spaces, and the repository may be cloned anywhere.
cp "$SELF" "$RUN/init.sh"
printf '%s\0' "$@" >"$RUN/argv"
pwd >"$RUN/cwd"
env -0 >"$RUN/env"
echo "${WHEELASSIST_UML_IFACES-vcan0}" >"$RUN/ifaces"
: >"$RUN/rwdirs"
for d in ${WHEELASSIST_UML_RW:-}; do
  [ -d "$d" ] || {
    echo "run-in-uml: WHEELASSIST_UML_RW: '$d' is not a directory" >&2
    exit 2
  }
  readlink -f "$d" >>"$RUN/rwdirs"
done
[ -t 1 ] && : >"$RUN/tty1"
[ -t 2 ] && : >"$RUN/tty2"
[ -n "${WHEELASSIST_UML_SYSTEMD:-}" ] && : >"$RUN/systemd"
if [ -n "${WHEELASSIST_UML_DEBUG:-}" ]; then LOG=/dev/stderr; else LOG=$RUN/console.log; fi
# UML backs guest memory with a file in $TMPDIR; tmpfs keeps it off the disk.
MEMDIR=/dev/shm
[ -d $MEMDIR ] && [ -w $MEMDIR ] || MEMDIR=/tmp
# UML runs in its own session so all its host processes die as one group. Its fds 3/4 (guest
# /dev/tty1, /dev/tty2) go through fifos and cat: UML would put a terminal into raw mode,
# breaking Ctrl-C.
mkfifo "$RUN/o" "$RUN/e"
cat "$RUN/o" &
c1=$!
cat "$RUN/e" >&2 &
c2=$!
TMPDIR=$MEMDIR setsid linux.uml mem="${WHEELASSIST_UML_MEM:-1G}" rootfstype=hostfs rootflags=/ ro \
  init="$RUN/init.sh" wheelassist_uml_run="$RUN" con=null con0=null,fd:1 con1=null,fd:3 \
  con2=null,fd:4 ssl=null quiet panic=-1 3>"$RUN/o" 4>"$RUN/e" </dev/null >>"$LOG" 2>&1 &
upid=$!
(
  trap 'kill $sp 2>/dev/null; exit 0' TERM
  sleep "${WHEELASSIST_UML_TIMEOUT:-900}" &
  sp=$!
  wait $sp
  : >"$RUN/timedout"
  kill -KILL -- "-$upid"
) 2>/dev/null &
wdog=$!
stop() {
  kill "$wdog" 2>/dev/null || :
  kill -KILL -- "-$upid" 2>/dev/null || :
}
trap 'stop; wait 2>/dev/null; exit 130' INT
trap 'stop; wait 2>/dev/null; exit 143' TERM HUP
set +e
{ wait "$upid"; } 2>/dev/null
krc=$?
set -e
stop
{ wait "$wdog" "$c1" "$c2"; } 2>/dev/null || : # stop also kills stray helpers
[ -s "$RUN/status" ] && exit "$(cat "$RUN/status")"
[ -e "$RUN/timedout" ] && {
  echo "run-in-uml: timed out after ${WHEELASSIST_UML_TIMEOUT:-900} s" >&2
  exit 124
}
echo "run-in-uml: guest gave no exit status (kernel rc=$krc)" >&2
[ -f "$RUN/console.log" ] && tail -n 30 "$RUN/console.log" >&2
exit 125
