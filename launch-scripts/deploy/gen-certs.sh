#!/usr/bin/env bash
# Makes a farm's certificates for the reference deployment (and the tests):
# a CA, and one directory per host laid out as the configs here expect,
#
#   OUT/ca/ca.pem, ca.key                 the farm's CA (keep ca.key offline)
#   OUT/router/certs/{ca.pem,router.pem,router.key}
#   OUT/<host>/certs/{ca.pem,<role>.pem,<role>.key}
#
# for each HOST=ROLE given (the certificate's common name is HOST, the
# identity the router's access-control list names; ROLE is the file name the
# role's config reads: monitor, bench, operator).
#
#   gen-certs.sh OUT ROUTER_SAN [HOST=ROLE ...]
#   gen-certs.sh /tmp/farm "DNS:router.tlroa.invalid,IP:127.0.0.1" \
#       monitor-1=monitor monitor-2=monitor bench=bench operator=operator
#
# ROUTER_SAN is the router certificate's subjectAltName: the names and
# addresses clients connect to it with. ECDSA P-256 keys, valid 30 days.
# An existing OUT/ca is reused (so a host can be added later).
set -euo pipefail
if [[ $# -lt 2 ]]; then
  sed -n '2,19p' "$0" >&2
  exit 2
fi
out="$1"
router_san="$2"
shift 2
days=30
mkdir -p "$out/ca"
key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }
if [[ ! -f "$out/ca/ca.pem" ]]; then
  key "$out/ca/ca.key"
  openssl req -x509 -new -key "$out/ca/ca.key" -sha256 -days "$days" \
    -subj "/CN=tlroa farm CA" \
    -addext "basicConstraints=critical,CA:TRUE" \
    -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -out "$out/ca/ca.pem"
fi
# sign HOST FILE_BASE EXTENSIONS
sign() {
  local host="$1" dir="$out/$1/certs" base="$2" ext="$3"
  mkdir -p "$dir"
  cp "$out/ca/ca.pem" "$dir/ca.pem"
  key "$dir/$base.key"
  openssl req -new -key "$dir/$base.key" -subj "/CN=$host" -out "$dir/$base.csr"
  openssl x509 -req -in "$dir/$base.csr" -CA "$out/ca/ca.pem" -CAkey "$out/ca/ca.key" \
    -CAcreateserial -sha256 -days "$days" -extfile <(printf '%s\n' "$ext") \
    -out "$dir/$base.pem" 2>/dev/null
  rm -f "$dir/$base.csr"
  chmod 600 "$dir/$base.key"
}
sign router router "basicConstraints=CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=serverAuth
subjectAltName=$router_san"
for hr in "$@"; do
  host="${hr%%=*}"
  role="${hr#*=}"
  if [[ -z "$host" || -z "$role" || "$host" == "$hr" ]]; then
    echo "gen-certs.sh: expected HOST=ROLE, got $hr" >&2
    exit 2
  fi
  sign "$host" "$role" "basicConstraints=CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=clientAuth
subjectAltName=DNS:$host"
done
echo "$out"
