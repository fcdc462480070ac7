#!/usr/bin/env bash
# Browser tests drive Debian's `chromium` through the playwright Python package (never a
# downloaded browser). Install the package when it is missing and we can (root with apt);
# otherwise the browser tests skip with a message naming the package, except under CI=true,
# where they must run and this script fails.
set -u
if command -v chromium >/dev/null 2>&1; then
  exit 0
fi
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
  echo "ensure-chromium: installing Debian package 'chromium' for the browser tests"
  export DEBIAN_FRONTEND=noninteractive
  (apt-get update -qq && apt-get install -y -qq chromium >/dev/null) || true
fi
if command -v chromium >/dev/null 2>&1; then
  exit 0
fi
if [ "${CI:-}" = "true" ]; then
  echo "ensure-chromium: Debian package 'chromium' is missing and could not be installed" >&2
  exit 1
fi
echo "ensure-chromium: Debian package 'chromium' is missing; browser tests will skip" \
     "(install it with: sudo apt-get install chromium)"
exit 0
