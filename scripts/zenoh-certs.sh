#!/usr/bin/env bash
# Creates the TLS material `configs/zenoh/secure.json5` expects: a private
# certificate authority, a router certificate (for localhost / 127.0.0.1 and
# any names given) and one client certificate per client name, all signed by
# that authority (the secure router requires client certificates: mutual TLS).
#
#   bash scripts/zenoh-certs.sh [OUT_DIR] [--host NAME_OR_IP ...] [--client NAME ...]
#
# OUT_DIR defaults to configs/zenoh/tls (git-ignored: keys never enter the
# repository). Existing files are kept unless --force is given. Needs openssl.
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
out="$repo/configs/zenoh/tls"
hosts=()
clients=()
force=0
while [ $# -gt 0 ]; do
    case "$1" in
        --host) hosts+=("$2"); shift 2 ;;
        --client) clients+=("$2"); shift 2 ;;
        --force) force=1; shift ;;
        -h|--help) sed -n '2,11p' "$0"; exit 0 ;;
        -*) echo "unknown option $1" >&2; exit 2 ;;
        *) out="$1"; shift ;;
    esac
done
[ ${#clients[@]} -gt 0 ] || clients=(client)
command -v openssl >/dev/null || { echo "openssl not found (apt-get install openssl)" >&2; exit 1; }
mkdir -p "$out"
chmod 700 "$out"
cd "$out"
if [ -f ca.pem ] && [ "$force" = 0 ]; then
    echo "$out/ca.pem exists: keeping it (use --force to replace everything)"
else
    openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out ca-key.pem 2>/dev/null
    openssl req -x509 -new -key ca-key.pem -sha256 -days 3650 -subj "/CN=priostack zenoh CA" \
        -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
        -out ca.pem
fi
# One leaf certificate signed by the CA: NAME, SAN list, extended key usage.
leaf() {
    local name="$1" san="$2" eku="$3"
    if [ -f "$name.pem" ] && [ "$force" = 0 ]; then return; fi
    openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$name-key.pem" 2>/dev/null
    openssl req -new -key "$name-key.pem" -subj "/CN=$name" -out "$name.csr"
    printf 'basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=%s\nsubjectAltName=%s\n' \
        "$eku" "$san" > "$name.ext"
    openssl x509 -req -in "$name.csr" -CA ca.pem -CAkey ca-key.pem -CAcreateserial -sha256 \
        -days 825 -extfile "$name.ext" -out "$name.pem" 2>/dev/null
    rm -f "$name.csr" "$name.ext"
}
san="DNS:localhost,IP:127.0.0.1"
for h in "${hosts[@]}"; do
    if [[ "$h" =~ ^[0-9.]+$|: ]]; then san="$san,IP:$h"; else san="$san,DNS:$h"; fi
done
leaf router "$san" serverAuth
for c in "${clients[@]}"; do
    leaf "$c" "DNS:$c" clientAuth
done
chmod 600 ./*-key.pem
echo "TLS material in $out: ca.pem, router.pem/router-key.pem, ${clients[*]/%/.pem}"
