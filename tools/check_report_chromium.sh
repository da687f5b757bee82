#!/usr/bin/env bash
# Render a vtxo-validate report in headless Chromium and check what it shows:
# the verdict, the provenance, the scoreboard and the cases table, that its
# script ran (data-ready on <body>) and that every image decoded (the page
# records loaded/total images on <body>).
#   usage: tools/check_report_chromium.sh RUN_DIR/report.html
# Chromium: Debian's package (apt-get install chromium).
set -euo pipefail
page=$(realpath "$1")
browser=$(command -v chromium || command -v chromium-browser || command -v google-chrome || true)
[ -n "$browser" ] || { echo "no Chromium found: apt-get install chromium" >&2; exit 2; }
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
flags=(--headless --no-sandbox --disable-gpu --hide-scrollbars --user-data-dir="$tmp/profile"
       --virtual-time-budget=10000 --run-all-compositor-stages-before-draw)
"$browser" "${flags[@]}" --dump-dom "file://$page" > "$tmp/dom.html" 2> "$tmp/err.log"
"$browser" "${flags[@]}" --window-size=1280,2000 --screenshot="$tmp/shot.png" "file://$page" \
    >/dev/null 2>> "$tmp/err.log"
for id in verdict provenance scoreboard cases; do
    grep -q "id=\"$id\"" "$tmp/dom.html" || { echo "rendered page lacks #$id" >&2; exit 1; }
done
images=$(grep -o 'data-images="[0-9]*/[0-9]*"' "$tmp/dom.html" | head -1 | sed 's/.*="\(.*\)"/\1/')
[ -n "$images" ] || { echo "the page's load script did not run" >&2; exit 1; }
grep -q 'data-ready="1"' "$tmp/dom.html" || { echo "the page's script did not finish" >&2; exit 1; }
loaded=${images%/*}; total=${images#*/}
[ "$loaded" = "$total" ] || { echo "only $loaded of $total figures decoded" >&2; exit 1; }
size=$(stat -c %s "$tmp/shot.png")
[ "$size" -gt 20000 ] || { echo "screenshot is only $size bytes: blank page?" >&2; exit 1; }
echo "report renders in $("$browser" --version 2>/dev/null | head -1): $images images decoded, screenshot $size bytes"
