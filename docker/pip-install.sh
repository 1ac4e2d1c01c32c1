#!/bin/sh
# pip install inside an image build, with what a machine behind a TLS proxy or without PyTorch's index
# needs, for this one command and never kept in a layer:
#   BUILD_CA_URL      a URL of a CA bundle for pip to trust (fetched to a temporary file, deleted after)
#   BUILD_FIND_LINKS  a URL of a folder of wheels (the local CPU torch wheel, served on loopback)
#   TORCH_INDEX_URL   a package index holding PyTorch's CPU-only wheels (an extra index)
set -eu
ca=""
if [ -n "${BUILD_CA_URL:-}" ]; then
    ca=$(mktemp)
    python3 -c 'import sys, urllib.request; urllib.request.urlretrieve(sys.argv[1], sys.argv[2])' "$BUILD_CA_URL" "$ca"
    export PIP_CERT="$ca"
fi
if [ -n "${BUILD_FIND_LINKS:-}" ]; then set -- --find-links "$BUILD_FIND_LINKS" "$@"; fi
if [ -n "${TORCH_INDEX_URL:-}" ]; then set -- --extra-index-url "$TORCH_INDEX_URL" "$@"; fi
status=0
pip install "$@" || status=$?
[ -z "$ca" ] || rm -f "$ca"
exit $status
