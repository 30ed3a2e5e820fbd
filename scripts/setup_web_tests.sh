#!/usr/bin/env bash
# Tools for the browser/glTF tests (tests/test_gltf_delivery.py): Debian's Chromium and the
# pinned npm packages of tests/web (gltf-validator, playwright-core, three, esbuild); and for
# the survey report's tests (tests/test_report.py) Chromium and poppler-utils' pdftoppm.
# Idempotent: installs only what is missing or out of date, so CI can call it every run.
#
#   scripts/setup_web_tests.sh
#
# Needs node >= 20 with npm on PATH, and apt-get (as root or through sudo) when
# /usr/bin/chromium or pdftoppm is missing. THERMAL3D_CHROMIUM=/path/to/chromium uses another binary.
# The tests fail with a message naming this script when the tools are missing, unless
# THERMAL3D_SKIP_WEB_TESTS=1 is set to skip them explicitly.
set -euo pipefail
cd "$(dirname "$0")/.."

chromium="${THERMAL3D_CHROMIUM:-/usr/bin/chromium}"
sudo=""
if [ "$(id -u)" -ne 0 ]; then sudo="sudo"; fi
if ! command -v pdftoppm >/dev/null 2>&1; then
  if ! command -v apt-get >/dev/null 2>&1; then
    echo "setup_web_tests: pdftoppm is missing and there is no apt-get; install" \
         "poppler-utils." >&2
    exit 1
  fi
  echo "setup_web_tests: installing poppler-utils with apt-get" >&2
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq poppler-utils >/dev/null
fi
if [ ! -x "$chromium" ]; then
  if [ -n "${THERMAL3D_CHROMIUM:-}" ]; then
    echo "setup_web_tests: THERMAL3D_CHROMIUM=$chromium is not an executable." >&2
    exit 1
  fi
  if ! command -v apt-get >/dev/null 2>&1; then
    echo "setup_web_tests: /usr/bin/chromium is missing and there is no apt-get; install" \
         "Chromium and set THERMAL3D_CHROMIUM to its path." >&2
    exit 1
  fi
  echo "setup_web_tests: installing chromium with apt-get" >&2
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq chromium >/dev/null
fi

if ! command -v node >/dev/null 2>&1 || ! command -v npm >/dev/null 2>&1; then
  echo "setup_web_tests: node and npm (node >= 20) are needed on PATH." >&2
  exit 1
fi
major="$(node -p 'process.versions.node.split(".")[0]')"
if [ "$major" -lt 20 ]; then
  echo "setup_web_tests: node $(node --version) is too old; playwright-core needs node >= 20." >&2
  exit 1
fi

cd tests/web
stamp="node_modules/.thermal3d-lock"
want="$(sha256sum package-lock.json | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "setup_web_tests: npm ci in tests/web" >&2
  npm ci --no-audit --no-fund --loglevel=error >&2
  echo "$want" > "$stamp"
fi
echo "setup_web_tests: ready ($("$chromium" --version 2>/dev/null | head -1), node $(node --version), $(pdftoppm -v 2>&1 | head -1))" >&2
