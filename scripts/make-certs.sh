#!/usr/bin/env bash
# Test/deployment PKI for the swarm's Zenoh links (TLS and mutual TLS), made with openssl.
#
#   scripts/make-certs.sh OUT_DIR NAME [NAME ...]
#
# writes OUT_DIR/ca.pem + ca.key (a new CA, unless OUT_DIR/ca.pem and ca.key exist already: then it
# signs with that CA, so hosts and robots can be added later) and, for every NAME,
# OUT_DIR/NAME.pem + NAME.key: a certificate with common name NAME and subject alternative names
# DNS:localhost, IP:127.0.0.1, DNS:NAME (and IP:NAME when NAME is an IPv4 address). Use a host name
# (or address) for each router and robot<N> / world / tool for the clients; a NAME of the form
# CN@HOST[,HOST...] (e.g. router-a@10.77.1.1,10.77.2.1,base.lab) gives common name CN and a SAN for
# every HOST.
#
# The certificates serve both as server (router listen) and client (mTLS connect) certificates.
# Environment: DAYS (default 825), CA_CN (default "gsl-swarm test CA"), KEY_BITS (default 2048).
set -euo pipefail

if [ "$#" -lt 2 ]; then
    echo "usage: $0 OUT_DIR NAME [NAME ...]   (e.g. $0 certs router-a router-b robot0 robot1 world)" >&2
    exit 2
fi
command -v openssl >/dev/null || { echo "$0: openssl not found" >&2; exit 1; }

out=$1; shift
days=${DAYS:-825}
bits=${KEY_BITS:-2048}
mkdir -p "$out"
umask 077

if [ ! -s "$out/ca.pem" ] || [ ! -s "$out/ca.key" ]; then
    openssl req -x509 -newkey "rsa:$bits" -nodes -sha256 -days "$days" \
        -keyout "$out/ca.key" -out "$out/ca.pem" -subj "/CN=${CA_CN:-gsl-swarm test CA}" \
        -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
fi

for spec in "$@"; do
    cn=${spec%%@*}
    hosts=${spec#*@}
    san="DNS:localhost,IP:127.0.0.1"
    IFS=',' read -r -a host_list <<< "$hosts"
    for host in "${host_list[@]}"; do
        if [[ "$host" =~ ^[0-9]+\.[0-9]+\.[0-9]+\.[0-9]+$ ]]; then
            san="$san,IP:$host"
        elif [ -n "$host" ] && [ "$host" != localhost ]; then
            san="$san,DNS:$host"
        fi
    done
    ext=$(mktemp)
    printf '%s\n' "basicConstraints=CA:FALSE" "keyUsage=critical,digitalSignature,keyEncipherment" \
        "extendedKeyUsage=serverAuth,clientAuth" "subjectAltName=$san" > "$ext"
    openssl req -newkey "rsa:$bits" -nodes -sha256 -keyout "$out/$cn.key" -out "$out/$cn.csr" \
        -subj "/CN=$cn" 2>/dev/null
    openssl x509 -req -in "$out/$cn.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" -CAcreateserial \
        -days "$days" -sha256 -extfile "$ext" -out "$out/$cn.pem" 2>/dev/null
    rm -f "$ext" "$out/$cn.csr"
    echo "$out/$cn.pem ($san)"
done
chmod 644 "$out"/*.pem
