#!/usr/bin/env bash
# Write a secure acr deployment (CA, per-agent identities, default-deny zenohd config, one Zenoh
# config per agent) for a list of rigs. All arguments go to `acr ops secure`; see docs/security.md.
#   ops/secure/generate.sh --rigs r1,r2 --router-host 10.0.0.5 --out deploy/
set -euo pipefail
command -v openssl >/dev/null || { echo "generate.sh: openssl is needed (apt-get install -y openssl)" >&2; exit 1; }
if command -v acr >/dev/null; then
  exec acr ops secure "$@"
fi
cd "$(dirname "$0")/../.."
exec cargo run --quiet -p acr -- ops secure "$@"
