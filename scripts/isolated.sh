#!/usr/bin/env bash
# Run a command in a fresh network namespace with only loopback up, where we are root and
# `unshare` works; otherwise run it as it is. ROS discovery is limited to localhost either way
# (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, set by the Makefile and the tests).
# Where a mount namespace can be made too, /dev/shm inside is a tmpfs of its own: the shared
# memory segments Fast DDS leaves behind for a process that was killed (dozens after a day of
# test runs, which slowed every later node's transport until a 1 kHz stream fell 1 s behind)
# go with the namespace, and no run sees another's.
set -euo pipefail
if [ "$(id -u)" = 0 ] && command -v unshare >/dev/null 2>&1 && command -v ip >/dev/null 2>&1 \
   && unshare -n true 2>/dev/null; then
  if unshare -n -m --propagation private true 2>/dev/null; then
    exec unshare -n -m --propagation private bash -c \
      'ip link set lo up && { mount -t tmpfs -o mode=1777 tmpfs /dev/shm 2>/dev/null || true; } && exec "$@"' \
      isolated "$@"
  fi
  exec unshare -n bash -c 'ip link set lo up && exec "$@"' isolated "$@"
fi
exec "$@"
