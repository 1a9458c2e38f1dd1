"""Screenshot a page in headless Chromium after it has rendered for a while (the figures of docs/events.md).

    python docs/figures/screenshot.py URL OUT.png [--wait 25] [--size 1800x1100]

``chromium --screenshot`` fires at the load event, before the rerun web viewer has fetched and drawn
its recording; this drives Chromium over the DevTools protocol instead: open the page, wait
``--wait`` seconds of real time, capture. Needs ``chromium`` on PATH and aiohttp (a dependency of
the project's plotly/kaleido stack). Only loopback URLs are opened; nothing else is fetched.
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import json
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync", "--hide-scrollbars"]


async def _capture(ws_url: str, url: str, out: Path, wait: float, width: int, height: int,
                   keys: list[str], key_interval: float, clicks: list[tuple[float, float]]) -> None:
    import aiohttp

    async with aiohttp.ClientSession() as session, session.ws_connect(ws_url, max_msg_size=0) as ws:
        counter = 0

        async def send(method, **params) -> int:
            nonlocal counter
            counter += 1
            await ws.send_str(json.dumps({"id": counter, "method": method, "params": params}))
            return counter

        async def call(method, **params):
            sent = await send(method, **params)
            while True:
                msg = json.loads((await ws.receive()).data)
                if msg.get("id") == sent:
                    return msg.get("result", {})

        await call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)
        await call("Page.enable")
        await call("Page.navigate", url=url)
        await asyncio.sleep(wait)
        for x, y in clicks:
            for kind in ("mouseMoved", "mousePressed", "mouseReleased"):
                await call("Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left", clickCount=1)
            await asyncio.sleep(3.0)
        for key in keys:
            name, code = {"right": ("ArrowRight", 39), "left": ("ArrowLeft", 37)}[key]
            for kind in ("rawKeyDown", "keyUp"):  # not awaited: the viewer reads at most one press per drawn frame,
                await send("Input.dispatchKeyEvent", type=kind, key=name, code=name, windowsVirtualKeyCode=code)
            await asyncio.sleep(key_interval)  # so presses are paced
        if keys:
            await call("Runtime.evaluate", expression="1")  # answered after the queued key events
            await asyncio.sleep(3.0)
        shot = await call("Page.captureScreenshot", format="png")
        out.write_bytes(base64.b64decode(shot["data"]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("url")
    parser.add_argument("out", type=Path)
    parser.add_argument("--wait", type=float, default=25.0, help="seconds to let the page render")
    parser.add_argument("--size", default="1800x1100", help="viewport WIDTHxHEIGHT in pixels")
    parser.add_argument("--port", type=int, default=9333, help="DevTools port (loopback)")
    parser.add_argument("--keys", default="", help="keys to press after the wait, e.g. 'right*254' (time steps)")
    parser.add_argument("--key-interval", type=float, default=0.25, help="seconds between key presses")
    parser.add_argument("--click", action="append", default=[], help="X,Y (pixels) to click after the wait, e.g. on "
                                                                     "the time bar to move the time cursor")
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        raise SystemExit("error: no chromium on PATH (apt-get install chromium)")
    profile = tempfile.mkdtemp(prefix="shot-")
    proc = subprocess.Popen([browser, *FLAGS, f"--user-data-dir={profile}", f"--remote-debugging-port={args.port}",
                             "--remote-debugging-address=127.0.0.1", f"--window-size={width},{height}", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for _ in range(100):
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{args.port}/json") as resp:
                    targets = [t for t in json.load(resp) if t.get("type") == "page"]
                if targets:
                    break
            except OSError:
                pass
            time.sleep(0.2)
        else:
            raise SystemExit("error: chromium's DevTools endpoint did not come up")
        keys = []
        for part in filter(None, args.keys.split(",")):
            name, _, count = part.partition("*")
            keys += [name] * int(count or 1)
        asyncio.run(_capture(targets[0]["webSocketDebuggerUrl"], args.url, args.out, args.wait, width, height, keys,
                             args.key_interval, [tuple(float(v) for v in c.split(",")) for c in args.click]))
        print(f"{args.out}: {args.out.stat().st_size:,} bytes")
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        shutil.rmtree(profile, ignore_errors=True)


if __name__ == "__main__":
    main()
