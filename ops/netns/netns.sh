#!/usr/bin/env bash
# A small network of hosts on one machine, for tests and rehearsals of a deployment:
#   PREFIX-router (10.77.0.1 to the rigs, 10.78.0.1 to the workstation), PREFIX-rig
#   (10.77.0.2) and PREFIX-ws (10.78.0.2), each link a veth pair. Needs root.
#   netns.sh up PREFIX      build it (idempotent: tears down a previous one first)
#   netns.sh down PREFIX    remove it
#   netns.sh cut PREFIX on|off   take the rig's link down / up (a partition)
# Addresses live only inside these namespaces; nothing is routed to the outside.
set -euo pipefail
cmd=${1:?usage: netns.sh up|down|cut PREFIX [on|off]}
p=${2:?usage: netns.sh up|down|cut PREFIX [on|off]}
[[ "$p" =~ ^[a-z0-9]{1,8}$ ]] || { echo "PREFIX must be 1-8 of [a-z0-9] (interface names are short)" >&2; exit 2; }

down() {
  for h in router rig ws; do ip netns del "$p-$h" 2>/dev/null || true; done
}

up() {
  down
  for h in router rig ws; do
    ip netns add "$p-$h"
    ip -n "$p-$h" link set lo up
  done
  ip link add "$p-r0" type veth peer name "$p-r1"
  ip link set "$p-r0" netns "$p-router"
  ip link set "$p-r1" netns "$p-rig"
  ip link add "$p-w0" type veth peer name "$p-w1"
  ip link set "$p-w0" netns "$p-router"
  ip link set "$p-w1" netns "$p-ws"
  ip -n "$p-router" addr add 10.77.0.1/24 dev "$p-r0"
  ip -n "$p-rig" addr add 10.77.0.2/24 dev "$p-r1"
  ip -n "$p-router" addr add 10.78.0.1/24 dev "$p-w0"
  ip -n "$p-ws" addr add 10.78.0.2/24 dev "$p-w1"
  for l in "router $p-r0" "rig $p-r1" "router $p-w0" "ws $p-w1"; do
    set -- $l
    ip -n "$p-$1" link set "$2" up
  done
}

case "$cmd" in
  up) up ;;
  down) down ;;
  cut)
    case "${3:-}" in
      on) ip -n "$p-rig" link set "$p-r1" down ;;
      off) ip -n "$p-rig" link set "$p-r1" up ;;
      *) echo "usage: netns.sh cut PREFIX on|off" >&2; exit 2 ;;
    esac ;;
  *) echo "usage: netns.sh up|down|cut PREFIX [on|off]" >&2; exit 2 ;;
esac
