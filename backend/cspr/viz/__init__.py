"""The live 3D view of cspr (``cspr viz``): a viser server fed by the Zenoh telemetry. See docs/viewer.md.

- :mod:`cspr.viz.feed`: the bus side (liveliness, newest telemetry per robot, events, e-stop);
- :mod:`cspr.viz.scene`: the 3D scene of one robot (frame, platform, ghost, cables coloured by tension, paths);
- :mod:`cspr.viz.polygon`: the feasible-polygon panel (the paper's Fig. 1, live);
- :mod:`cspr.viz.server`: the viser server, its panel and the render loop.
"""

from __future__ import annotations

import logging
import signal
import threading
from collections.abc import Callable, Sequence

from cspr.bus.zenoh_config import BusConfig
from cspr.settings import Settings

log = logging.getLogger(__name__)

__all__ = ["console_url", "run", "split_list"]


def split_list(values: Sequence[str] | str | None) -> list[str]:
    """``["a,b", "c"]`` or ``"a,b,c"`` -> ``["a", "b", "c"]``; None or empty -> []."""
    if not values:
        return []
    if isinstance(values, str):
        values = [values]
    return [part.strip() for v in values for part in v.split(",") if part.strip()]


def console_url(settings: Settings) -> str:
    """The console the view links to: ``viz_console_url``, else the job service's root page."""
    if settings.viz_console_url:
        return settings.viz_console_url
    host = "127.0.0.1" if settings.api_host in ("0.0.0.0", "::", "") else settings.api_host
    return f"http://{host}:{settings.api_port}/"


def run(
    settings: Settings,
    host: str | None = None,
    port: int | None = None,
    connect: Sequence[str] | None = None,
    robot_ids: Sequence[str] | None = None,
    robot_model: str | None = None,
    mode: str | None = None,
    on_ready: Callable[[str], None] | None = None,
) -> int:
    """Serve the view until SIGINT/SIGTERM. Arguments that are not None override the ``viz_*`` settings;
    ``on_ready(line)`` gets the line naming the URL really served (the CLI prints it)."""
    from cspr.viz.feed import BusFeed
    from cspr.viz.server import VizOptions, VizServer

    endpoints = split_list(connect) or split_list(settings.viz_zenoh_connect)
    bus = BusConfig.from_settings(settings, listen=[], connect=endpoints, mode=mode)
    ids = split_list(robot_ids) or split_list(settings.viz_robot_ids)
    feed = BusFeed(bus, ids).start()
    opts = VizOptions(
        host=host or settings.viz_host,
        port=settings.viz_port if port is None else port,
        robot_model=robot_model if robot_model is not None else settings.viz_robot_model,
        robots_dir=settings.robots_dir,
        fps=settings.viz_fps,
        polygon_hz=settings.viz_polygon_hz,
        trace_points=settings.viz_trace_points,
        console_url=console_url(settings),
    )
    try:
        viewer = VizServer(feed, opts).start()
    except BaseException:
        feed.close()
        raise
    done = threading.Event()

    def _signal(signum: int, _frame: object) -> None:
        log.info("signal %d: stopping the viewer", signum)
        done.set()

    signal.signal(signal.SIGINT, _signal)
    signal.signal(signal.SIGTERM, _signal)
    # the port may differ from the asked one when it was busy: report the real URL
    line = f"cspr viewer: {viewer.url} (bus {', '.join(endpoints)}; robots: {', '.join(ids) or 'all'})"
    log.info("%s", line)
    if on_ready is not None:
        on_ready(line)
    try:
        while not done.wait(0.5):
            pass
    finally:
        viewer.stop()
        feed.close()
    return 0
