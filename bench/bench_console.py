"""Benchmark of the operator console (``make bench``): a real ``cspr core`` and the job service serving the built
console on loopback (tests/browser/console_stack.py), driven by Debian's Chromium through Playwright.

Measures:

- **bundle size**: every file of ``frontend/dist`` raw and gzip-compressed (level 9, what a reverse proxy sends);
- **page load to interactive**, ``--loads`` cold loads each in a new browser context (empty cache):
  - *sign-in*: from ``page.goto`` to the Token field being visible and enabled;
  - *console*: with the token already in the tab's session storage, from ``page.goto`` to the first live tension
    value on the robot screen (the page has loaded, signed in, opened the stream and drawn a telemetry message);
  plus the browser's own ``domInteractive`` of the navigation;
- **telemetry lag, bus to page**: the robot screen carries the ``seq`` and ``wall_time`` of the telemetry message it
  shows (attributes of the panel). A MutationObserver in the page stamps each new ``seq`` with the page's clock
  (``performance.timeOrigin + performance.now()``, the same machine's clock as the core's ``wall_time``) after React
  has committed it to the DOM. Lag = page time - the core's ``wall_time`` of that message: it includes the core's
  publication, Zenoh, the job service's coalescing to ``CSPR_API_STREAM_HZ`` (each socket is sent the newest
  message once per 1/hz; at 200 Hz on the bus that message is at most 5 ms old), the WebSocket and one animation
  frame.

The machine (CPU, cores, load) is printed with the table; figures go to ``out/bench_console.json``.

Usage: python bench/bench_console.py [--seconds S] [--loads N] [--out out/bench_console.json]
"""

from __future__ import annotations

import argparse
import gzip
import json
import sys
import time
from pathlib import Path

import numpy as np
from bench_machine import machine

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "tests"), str(ROOT / "tests" / "browser")]

from console_stack import DIST, ConsoleStack  # noqa: E402
from playwright.sync_api import sync_playwright  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
OBSERVER = """
() => {
  window.__lag = [];
  const el = document.querySelector('[data-seq]');
  let last = null;
  const rec = () => {
    const s = el.getAttribute('data-seq'), w = el.getAttribute('data-wall-time');
    if (s !== null && s !== last && w !== null) {
      last = s;
      window.__lag.push([Number(s), performance.timeOrigin + performance.now() - Number(w) * 1000]);
    }
  };
  new MutationObserver(rec).observe(el, {attributes: true, attributeFilter: ['data-seq']});
}
"""


def bundle() -> dict:
    files = [p for p in DIST.rglob("*") if p.is_file() and p.name != ".stamp"]
    raw = sum(p.stat().st_size for p in files)
    gz = sum(len(gzip.compress(p.read_bytes(), 9)) for p in files)
    js = [p for p in files if p.suffix == ".js"]
    return {
        "files": len(files),
        "raw_kB": raw / 1000,
        "gzip_kB": gz / 1000,
        "js_gzip_kB": sum(len(gzip.compress(p.read_bytes(), 9)) for p in js) / 1000,
    }


def pct(v: list[float]) -> dict:
    a = np.asarray(v)
    return {"n": len(v), "p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="telemetry lag sampling time [s]")
    ap.add_argument("--loads", type=int, default=10, help="cold page loads of each kind")
    ap.add_argument("--out", default=str(ROOT / "out" / "bench_console.json"))
    a = ap.parse_args()
    before = machine()
    res: dict = {"bundle": bundle()}
    st = ConsoleStack().start()
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            token = st.tokens["operator"]
            signin, console, dom = [], [], []
            for k in range(a.loads + 1):  # the first load of each kind warms the service and is dropped
                ctx = browser.new_context(viewport={"width": 1280, "height": 800})
                page = ctx.new_page()
                t0 = time.perf_counter()
                page.goto(st.url + "/")
                page.get_by_label("Token").wait_for(state="visible")
                t1 = time.perf_counter()
                d = page.evaluate("performance.getEntriesByType('navigation')[0].domInteractive")
                ctx.close()
                ctx = browser.new_context(viewport={"width": 1280, "height": 800})
                ctx.add_init_script(f"sessionStorage.setItem('cspr.console.token', {json.dumps(token)})")
                page = ctx.new_page()
                t2 = time.perf_counter()
                page.goto(st.url + "/")
                page.wait_for_function("document.querySelector('[data-testid=tension-1]') !== null", timeout=30_000)
                t3 = time.perf_counter()
                ctx.close()
                if k:
                    signin.append((t1 - t0) * 1e3)
                    console.append((t3 - t2) * 1e3)
                    dom.append(float(d))
            res["load_signin_ms"] = pct(signin)
            res["load_console_live_ms"] = pct(console)
            res["dom_interactive_ms"] = pct(dom)

            ctx = browser.new_context(viewport={"width": 1280, "height": 800})
            ctx.add_init_script(f"sessionStorage.setItem('cspr.console.token', {json.dumps(token)})")
            page = ctx.new_page()
            page.goto(st.url + "/")
            page.wait_for_function("document.querySelector('[data-seq]')?.getAttribute('data-seq')", timeout=30_000)
            page.evaluate(OBSERVER)
            time.sleep(a.seconds)
            lag = page.evaluate("window.__lag")
            ctx.close()
            browser.close()
        seqs = [int(s) for s, _ in lag]
        res["lag_ms"] = pct([float(v) for _, v in lag])
        res["lag_ms"]["rate_hz"] = len(lag) / a.seconds
        res["lag_ms"]["seq_span"] = (max(seqs) - min(seqs)) if seqs else 0
    finally:
        st.stop()
    res["machine"] = {"before": before, "after": machine()}
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1))
    b = res["bundle"]
    print(f"machine: {res['machine']['before']}")
    print(
        f"bundle: {b['files']} files, {b['raw_kB']:.1f} kB raw, {b['gzip_kB']:.1f} kB gzip "
        f"(JS {b['js_gzip_kB']:.1f} kB)"
    )
    for key, what in (
        ("load_signin_ms", "load to sign-in form interactive"),
        ("load_console_live_ms", "load to console with a live tension"),
        ("dom_interactive_ms", "domInteractive"),
        ("lag_ms", "telemetry bus -> page"),
    ):
        r = res[key]
        print(f"{what:40s} n={r['n']:4d}  p50 {r['p50']:7.1f} ms  p99 {r['p99']:7.1f} ms  max {r['max']:7.1f} ms")
    print(f"page updates: {res['lag_ms']['rate_hz']:.1f} per second; figures in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
