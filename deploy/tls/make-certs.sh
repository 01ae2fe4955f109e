#!/usr/bin/env bash
# Certificates for the robot-laptop link: a CA, and one bundle (ca.pem, cert.pem, key.pem) for the router
# and for each role on the bus — gateway, mapping, planner, predictor, mpc and operator (the person at
# the tools: `bvip guide`, `bvip estop`, `bvip call`) — for `bus.tls` (BVIP_BUS__TLS=<bundle folder>).
# Nothing here is committed: the output folder is ignored by git.
#
#   deploy/tls/make-certs.sh                       # CA + a bundle per role in deploy/tls/certs
#   deploy/tls/make-certs.sh --router-names laptop.local,192.168.1.10
#   deploy/tls/make-certs.sh --identity tablet:bvip-tablet   # one more bundle signed by the same CA
#
# Copy certs/gateway/ to the robot; the others stay on the laptop. The CA's key, which signs new bundles,
# is kept outside the project (--ca-dir): every container mounts deploy/, and none may read it; the
# secured compose files mount each container its own bundle only. The router's certificate names every
# host name or address clients connect to (--router-names; a client refuses a router whose certificate
# does not name the host it dialled). The certificates' common names, bvip-<role>, are the identities
# the router's access control knows (bus.access_control.identities): only bvip-mpc may command motion and
# the leash, only bvip-operator the goal and the e-stop, only bvip-gateway publish the robot's sensors.
#
# Options:
#   --out DIR               output folder [deploy/tls/certs]
#   --router-names LIST     extra DNS names or IP addresses of the router, comma separated
#                           (always: router, localhost, 127.0.0.1, host.docker.internal, this host's name)
#   --identity NAME:CN      only add bundle NAME with common name CN (the CA must exist)
#   --ca-dir DIR            the CA's key and certificate [$BVIP_CA_DIR, else one folder per --out under
#                           ${XDG_DATA_HOME:-~/.local/share}/bvip/ca/]; a CA key left in OUT/ca by an
#                           earlier version is moved there
#   --owner UID[:GID]       chown the bundles (10001:10001: the containers' user; needs root; or run the
#                           containers as yourself: BVIP_USER=$(id -u):$(id -g))
#   --days N                validity [825]
# Keys: EC P-256, unencrypted PKCS#8 (what Zenoh's TLS reads), mode 0600.
set -euo pipefail

here="$(cd "$(dirname "$0")" && pwd)"
out="$here/certs"
router_names=""
identity=""
ca_dir="${BVIP_CA_DIR:-}"
owner=""
days=825

while [ $# -gt 0 ]; do
    case "$1" in
        --out) out="$2"; shift 2 ;;
        --router-names) router_names="$2"; shift 2 ;;
        --identity) identity="$2"; shift 2 ;;
        --ca-dir) ca_dir="$2"; shift 2 ;;
        --owner) owner="$2"; shift 2 ;;
        --days) days="$2"; shift 2 ;;
        -h|--help) sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
        *) echo "make-certs.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
    esac
done
command -v openssl >/dev/null || { echo "make-certs.sh: needs openssl" >&2; exit 1; }
umask 077
mkdir -p "$out"
out="$(cd "$out" && pwd)"
if [ -z "$ca_dir" ]; then
    # One CA per output folder, as before, but out of the tree the containers mount.
    id="$(printf '%s' "$out" | sha256sum | cut -c1-16)"
    ca_dir="${XDG_DATA_HOME:-$HOME/.local/share}/bvip/ca/$id"
fi
mkdir -p "$ca_dir"
ca_dir="$(cd "$ca_dir" && pwd)"
case "$ca_dir/" in
    "$(cd "$here/.." && pwd)"/*) echo "make-certs.sh: warning: $ca_dir is under deploy/, which every container mounts: keep the CA key elsewhere (--ca-dir)" >&2 ;;
esac
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

new_key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }

ca_key="$ca_dir/ca.key"
ca_pem="$ca_dir/ca.pem"
if [ ! -f "$ca_key" ] && [ -f "$out/ca/ca.key" ]; then
    mv "$out/ca/ca.key" "$ca_key"
    mv "$out/ca/ca.pem" "$ca_pem"
    rmdir "$out/ca" 2>/dev/null || true
    echo "CA: moved out of $out/ca to $ca_dir (containers mount deploy/)"
fi
if [ ! -f "$ca_key" ]; then
    [ -z "$identity" ] || { echo "make-certs.sh: no CA in $ca_dir to sign $identity" >&2; exit 1; }
    new_key "$ca_key"
    openssl req -x509 -new -key "$ca_key" -sha256 -days "$days" -subj "/CN=bvip-ca" \
        -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
        -out "$ca_pem" 2>/dev/null
    echo "CA: $ca_pem (its key beside it: keep it off the robot and out of the containers)"
fi

# bundle NAME CN [SAN]: key, CSR, certificate signed by the CA, and the CA's certificate, in $out/NAME.
bundle() {
    local name="$1" cn="$2" san="${3:-}" dir="$out/$1"
    mkdir -p "$dir"
    new_key "$dir/key.pem"
    openssl req -new -key "$dir/key.pem" -subj "/CN=$cn" -out "$work/$name.csr" 2>/dev/null
    {
        echo "basicConstraints=critical,CA:FALSE"
        echo "keyUsage=critical,digitalSignature,keyEncipherment"
        echo "extendedKeyUsage=serverAuth,clientAuth"
        [ -z "$san" ] || echo "subjectAltName=$san"
    } >"$work/$name.ext"
    openssl x509 -req -in "$work/$name.csr" -CA "$ca_pem" -CAkey "$ca_key" -CAcreateserial \
        -CAserial "$work/ca.srl" -days "$days" -sha256 -extfile "$work/$name.ext" \
        -out "$dir/cert.pem" 2>/dev/null
    cp "$ca_pem" "$dir/ca.pem"
    chmod 0644 "$dir/cert.pem" "$dir/ca.pem"
    chmod 0600 "$dir/key.pem"
    chmod 0755 "$dir"
    [ -z "$owner" ] || chown -R "$owner" "$dir"
    echo "$name: $dir (CN=$cn${san:+, $san})"
}

chmod 0755 "$out"
if [ -n "$identity" ]; then
    bundle "${identity%%:*}" "${identity#*:}"
    exit 0
fi

san="DNS:router,DNS:localhost,IP:127.0.0.1,DNS:host.docker.internal"
host="$(hostname 2>/dev/null || true)"
[ -z "$host" ] || san="$san,DNS:$host,DNS:$host.local"
IFS=',' read -ra extra <<<"$router_names"
for n in "${extra[@]}"; do
    [ -n "$n" ] || continue
    if [[ "$n" =~ ^[0-9.]+$ || "$n" == *:* ]]; then san="$san,IP:$n"; else san="$san,DNS:$n"; fi
done
bundle router bvip-router "$san"
for role in gateway mapping planner predictor mpc operator; do
    bundle "$role" "bvip-$role"
done
