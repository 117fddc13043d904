"""Helpers of the viewer tests and bench/bench_viz.py: a viewer (feed + viser server) on a real ``cspr core``.

Everything binds 127.0.0.1 on free ports; every wait is bounded.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable

from cspr.bus.zenoh_config import BusConfig
from cspr.viz.feed import BusFeed
from cspr.viz.server import VizOptions, VizServer

#: Chromium flags that render WebGL in software (swiftshader) in a headless container.
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--use-gl=swiftshader",
    "--ignore-gpu-blocklist",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def start_viewer(*endpoints: str, robot_ids: tuple[str, ...] = (), **options: object) -> VizServer:
    """A started viewer on a free port connected to the given Zenoh endpoints (stop it with stop_viewer)."""
    feed = BusFeed(BusConfig(mode="peer", listen=(), connect=endpoints), robot_ids).start()
    try:
        return VizServer(feed, VizOptions(port=0, **options)).start()
    except BaseException:
        feed.close()
        raise


def stop_viewer(viewer: VizServer) -> None:
    viewer.stop()
    viewer.feed.close()


def wait_until(predicate: Callable[[], object], timeout: float, what: str, period: float = 0.02) -> object:
    """Poll predicate until it returns something truthy (returned) or fail after timeout seconds."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {timeout} s")
        time.sleep(period)


_ATTR = re.compile(r'<(?:circle|g) class="(vertex|centroid)" data-l1="([^"]+)" data-l2="([^"]+)"')


def svg_points(svg: str) -> tuple[list[tuple[float, float]], tuple[float, float] | None]:
    """(vertices, centroid) as sent to the browser in the polygon panel's SVG (their data-l1/l2 attributes)."""
    verts, centroid = [], None
    for kind, a, b in _ATTR.findall(svg):
        if kind == "vertex":
            verts.append((float(a), float(b)))
        else:
            centroid = (float(a), float(b))
    return verts, centroid
