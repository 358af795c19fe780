#!/usr/bin/env bash
# A screenshot of the drive viewer (scripts/view_drive.py, docs/viewer.md) in headless Chromium:
#
#   bash scripts/screenshot_viewer.sh DRIVE_OUT [SCENE_DIR] OUT.png
#
# Serves the viewer on 127.0.0.1 (a free port), opens it in headless Chromium (Debian package
# `chromium`; WebGL through SwiftShader, no GPU needed) driven over its DevTools protocol, waits until
# the rendered scene stops changing, and writes OUT.png (a 256-colour PNG). Fails on a blank page: one
# flat colour, too few colours, a page without the viewer's canvas, or an error page (no WebGL,
# unreachable server). Bounded: everything stops after TRIG_SCREENSHOT_TIMEOUT seconds (180), and the
# viewer and Chromium are killed on exit.
#
# Environment: TRIG_PYTHON (default .venv/bin/python), CHROMIUM (default chromium),
# TRIG_SCREENSHOT_SIZE (1280x800), TRIG_VIEW_ARGS (more options for view_drive.py, e.g. "--frame 40").
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [ "$#" -eq 2 ]; then
  DRIVE="$1" SCENE="" OUT="$2"
elif [ "$#" -eq 3 ]; then
  DRIVE="$1" SCENE="$2" OUT="$3"
else
  echo "usage: $0 DRIVE_OUT [SCENE_DIR] OUT.png" >&2
  exit 2
fi
PY="${TRIG_PYTHON:-$ROOT/.venv/bin/python}"
CHROMIUM="${CHROMIUM:-chromium}"
TIMEOUT="${TRIG_SCREENSHOT_TIMEOUT:-180}"
SIZE="${TRIG_SCREENSHOT_SIZE:-1280x800}"
command -v "$CHROMIUM" > /dev/null ||
  { echo "screenshot_viewer: '$CHROMIUM' not found (Debian: apt-get install -y chromium; or set CHROMIUM)" >&2; exit 1; }
[ -x "$PY" ] || { echo "screenshot_viewer: no Python at $PY (run scripts/install_deps.sh, or set TRIG_PYTHON)" >&2; exit 1; }
"$PY" -c "import viser, PIL" 2> /dev/null ||
  { echo "screenshot_viewer: $PY lacks viser or Pillow (pip install viser; see docs/viewer.md)" >&2; exit 1; }

WORK="$(mktemp -d)"
VIEWER_PID=""
cleanup() {
  if [ -n "$VIEWER_PID" ]; then kill "$VIEWER_PID" 2> /dev/null || true; wait "$VIEWER_PID" 2> /dev/null || true; fi
  rm -rf "$WORK"
}
trap cleanup EXIT

# The viewer, on loopback, stops by itself after the time limit.
VIEW_ARGS=("$DRIVE" --host 127.0.0.1 --port 0 --seconds "$TIMEOUT")
[ -n "$SCENE" ] && VIEW_ARGS+=(--scene "$SCENE")
# shellcheck disable=SC2206  # word splitting of the extra options is wanted
[ -n "${TRIG_VIEW_ARGS:-}" ] && VIEW_ARGS+=(${TRIG_VIEW_ARGS})
START=$(date +%s.%N)
"$PY" "$ROOT/scripts/view_drive.py" "${VIEW_ARGS[@]}" > "$WORK/viewer.log" 2>&1 &
VIEWER_PID=$!
URL=""
for _ in $(seq 1 $((TIMEOUT * 5))); do
  URL="$(grep -o 'http://127\.0\.0\.1:[0-9]*' "$WORK/viewer.log" | head -1 || true)"
  [ -n "$URL" ] && break
  kill -0 "$VIEWER_PID" 2> /dev/null || break
  sleep 0.2
done
if [ -z "$URL" ]; then
  echo "screenshot_viewer: the viewer did not start:" >&2
  sed 's/^/  /' "$WORK/viewer.log" >&2
  exit 1
fi
sed 's/^/screenshot_viewer: /' "$WORK/viewer.log"

timeout --kill-after=10 "$TIMEOUT" "$PY" - "$CHROMIUM" "$URL" "$OUT" "$SIZE" "$WORK" "$START" <<'EOF'
"""Headless Chromium over the DevTools protocol: open the page, wait for a stable render, check, save."""
import base64, io, json, os, signal, subprocess, sys, time, urllib.request
from pathlib import Path

from PIL import Image, ImageChops, ImageStat
from websockets.sync.client import connect

chromium, url, out, size, work, start = sys.argv[1], sys.argv[2], Path(sys.argv[3]), sys.argv[4], Path(sys.argv[5]), float(sys.argv[6])
width, height = (int(v) for v in size.lower().split("x"))
profile = work / "chromium"
flags = [
    "--headless=new", "--no-sandbox", "--disable-dev-shm-usage", f"--user-data-dir={profile}",
    f"--window-size={width},{height}", "--hide-scrollbars", "--remote-debugging-port=0",
    # WebGL without a GPU: ANGLE on SwiftShader (Chromium refuses software WebGL without the last flag).
    "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist",
    # Loopback only: nothing else resolves, and none of the browser's own background traffic.
    "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--no-first-run", "--no-default-browser-check",
    "--disable-extensions", "--mute-audio", "about:blank",
]
(profile / "DevToolsActivePort").unlink(missing_ok=True)  # a stale one would name a dead port
proc = subprocess.Popen([chromium, *flags], stdout=subprocess.DEVNULL, stderr=open(work / "chromium.log", "wb"),
                        start_new_session=True)


def fail(message):
    print(f"screenshot_viewer: {message}", file=sys.stderr)
    sys.exit(1)


def blank_reason(img):
    """Why the image is not a picture of a scene, or None."""
    small = img.convert("RGB").resize((320, 200))
    if max(ImageStat.Stat(small).stddev) < 4:
        return "one flat colour"
    colours = small.getcolors(320 * 200)
    if len(colours) < 64:
        return f"only {len(colours)} colours (a page of text, not a rendered scene)"
    if max(c for c, _ in colours) > 0.9 * 320 * 200:
        return "more than 90 % of one colour"
    return None


try:
    port_file = profile / "DevToolsActivePort"
    for _ in range(300):
        if port_file.is_file() and port_file.read_text().count("\n") >= 1:
            break
        if proc.poll() is not None:
            fail(f"{chromium} exited with {proc.returncode}: {(work / 'chromium.log').read_text()[-500:]}")
        time.sleep(0.1)
    else:
        fail(f"{chromium} opened no DevTools port in 30 s")
    port = int(port_file.read_text().split()[0])
    page = None
    for _ in range(50):
        try:
            targets = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10))
            page = next((t for t in targets if t.get("type") == "page"), None)
        except OSError:
            pass
        if page is not None:
            break
        time.sleep(0.2)
    else:
        fail(f"{chromium}'s DevTools on 127.0.0.1:{port} lists no page")
    with connect(page["webSocketDebuggerUrl"], max_size=None, open_timeout=10) as ws:
        ids = iter(range(1, 1 << 30))

        def cdp(method, **params):
            i = next(ids)
            ws.send(json.dumps({"id": i, "method": method, "params": params}))
            while True:
                msg = json.loads(ws.recv(timeout=60))
                if msg.get("id") == i:
                    if "error" in msg:
                        fail(f"DevTools {method}: {msg['error'].get('message')}")
                    return msg.get("result", {})

        def js(expr):
            r = cdp("Runtime.evaluate", expression=expr, returnByValue=True)
            return r.get("result", {}).get("value")

        cdp("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)
        t_nav = time.time()
        nav = cdp("Page.navigate", url=url)
        if nav.get("errorText"):
            fail(f"{url}: {nav['errorText']}")
        prev, stable_since, shot, t_first = None, None, None, None
        deadline = t_nav + max(30.0, float(os.environ.get("TRIG_SCREENSHOT_TIMEOUT", "180")) - 20)
        while time.time() < deadline:
            time.sleep(1.0)
            state = js("JSON.stringify({canvas: !!document.querySelector('canvas'), "
                       "text: (document.body ? document.body.innerText : '').slice(0, 4000)})")
            state = json.loads(state or "{}")
            text = state.get("text", "")
            for bad in ("WebGL unavailable", "ERR_", "can’t be reached", "can't be reached", "Unsupported browser"):
                if bad in text:
                    fail(f"the page shows an error ('{bad}'): {' '.join(text.split())[:200]}")
            if not state.get("canvas"):
                continue
            # The software-rendering notice is expected here (SwiftShader); it would cover the scene.
            js("document.querySelectorAll('.mantine-Notification-root, .mantine-Notifications-notification')"
               ".forEach(e => e.remove())")
            data = base64.b64decode(cdp("Page.captureScreenshot", format="png")["data"])
            img = Image.open(io.BytesIO(data)).convert("RGB")
            if blank_reason(img) is not None:
                prev, stable_since = img, None
                continue
            t_first = t_first or time.time()
            diff = None if prev is None else ImageStat.Stat(ImageChops.difference(img.resize((320, 200)), prev.resize((320, 200)))).mean
            prev = img
            if diff is not None and max(diff) < 0.5:
                stable_since = stable_since or time.time()
                if time.time() - stable_since >= 2.0:
                    shot = img
                    break
            else:
                stable_since = None
        if shot is None:
            reason = "it never settled" if prev is not None and blank_reason(prev) is None else \
                f"it stayed blank ({blank_reason(prev) if prev is not None else 'no canvas'})"
            fail(f"no screenshot of {url} within the time limit: {reason}")
    t_done = time.time()
    out.parent.mkdir(parents=True, exist_ok=True)
    shot.quantize(colors=256, method=Image.Quantize.FASTOCTREE).save(out, optimize=True)
    reason = blank_reason(Image.open(out))
    if reason:
        fail(f"{out}: blank after saving ({reason})")
    print(f"screenshot_viewer: wrote {out} ({out.stat().st_size // 1024} KB, {width}x{height}); "
          f"the page showed the scene {t_first - t_nav:.1f} s after opening and stopped changing at {stable_since - t_nav:.1f} s "
          f"({t_done - start:.1f} s from the viewer's start)")
finally:
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=10)
    except (ProcessLookupError, subprocess.TimeoutExpired):
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
EOF
