#!/bin/sh
# The proxy's start: certificates, then nginx in the foreground.
#
# /certs (the `certs` volume) holds server.pem and server.key, the certificate nginx serves, and ca.pem, the
# CA the robots verify it against (FIL_CA_BUNDLE=/certs/ca.pem, mounted read-only in each robot).
#   - The operator's own: put server.pem (the chain), server.key and ca.pem in the volume before `up`;
#     they are used as they are.
#   - Otherwise, on the first start: a private CA (ca.pem, ca.key; 10 years) and a server certificate it
#     signs (825 days) for the names in FIL_TLS_HOSTS (comma-separated DNS names or IP addresses; the
#     compose network's `proxy`, localhost and 127.0.0.1 always). Kept in the volume, so restarts reuse them.
# FIL_HTTPS_PORT: the HTTPS port as clients outside see it (plain HTTP is redirected there).
set -eu
CERTS=/certs
HTTPS_PORT=${FIL_HTTPS_PORT:-443}

log() { echo "[fil-proxy] $*"; }

if [ -s "$CERTS/server.pem" ] && [ -s "$CERTS/server.key" ]; then
    log "serving the certificate in $CERTS/server.pem ($(openssl x509 -in "$CERTS/server.pem" -noout -subject))"
else
    log "no certificate in $CERTS: making a private CA and a server certificate"
    work=$(mktemp -d)
    san="DNS:proxy,DNS:localhost,IP:127.0.0.1"
    for h in $(echo "${FIL_TLS_HOSTS:-}" | tr ',' ' '); do
        case $h in
        *[!0-9.]*) san="$san,DNS:$h" ;;  # a name (IPv6 literals are not taken here)
        *) san="$san,IP:$h" ;;
        esac
    done
    openssl req -x509 -new -nodes -newkey ec -pkeyopt ec_paramgen_curve:P-256 -days 3650 \
        -subj "/CN=FIL Cloud private CA" -keyout "$work/ca.key" -out "$work/ca.pem" \
        -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
    openssl req -new -nodes -newkey ec -pkeyopt ec_paramgen_curve:P-256 -subj "/CN=proxy" \
        -keyout "$work/server.key" -out "$work/server.csr" 2>/dev/null
    printf 'subjectAltName=%s\nbasicConstraints=CA:FALSE\nkeyUsage=digitalSignature\nextendedKeyUsage=serverAuth\n' \
        "$san" >"$work/ext.cnf"
    openssl x509 -req -in "$work/server.csr" -CA "$work/ca.pem" -CAkey "$work/ca.key" -CAcreateserial \
        -days 825 -extfile "$work/ext.cnf" -out "$work/server.pem" 2>/dev/null
    chmod 600 "$work/ca.key" "$work/server.key"
    chmod 644 "$work/ca.pem" "$work/server.pem"
    # the key and certificate first, the CA the robots read last: a robot that sees ca.pem sees a ready proxy
    mv "$work/ca.key" "$work/server.key" "$work/server.pem" "$CERTS/"
    mv "$work/ca.pem" "$CERTS/ca.pem"
    rm -rf "$work"
    log "certificate for $san, signed by the private CA in $CERTS/ca.pem"
fi
[ -s "$CERTS/ca.pem" ] || log "warning: no $CERTS/ca.pem; robots need FIL_CA_BUNDLE pointing at the CA that signed server.pem"

# the redirect's target carries the public port unless it is 443
if [ "$HTTPS_PORT" = 443 ]; then target='https://$host'; else target="https://\$host:$HTTPS_PORT"; fi
sed "s|@HTTPS_TARGET@|$target|g" /etc/fil-proxy/nginx.conf.in >/etc/nginx/fil.conf
nginx -t -c /etc/nginx/fil.conf 2>&1 | sed 's/^/[fil-proxy] /'
exec nginx -c /etc/nginx/fil.conf -g 'daemon off;'
