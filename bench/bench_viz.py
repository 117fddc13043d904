"""Benchmark of the live 3D view (cspr viz) on a real ``cspr core`` over Zenoh on 127.0.0.1.

The viewer runs in this process (so its Python cost per frame and its CPU are this process's); the browser clients
are websocket clients in a child process speaking viser's wire format (they decode every message, as a browser
would, but draw nothing). The robot moves back and forth the whole time, so every frame changes.

Figures:
- frames per second delivered to one client (websocket messages that carry a cable update), and with 5 clients;
- Python cost per frame (pose + cables + ghost + trace, inside ``server.atomic()``) and per polygon panel update;
- CPU of the viewer process (zenoh threads, render loop, viser's event loop) with 1 and 5 clients [% of one core];
- resident memory at the start and after a long run with one client (``--long-seconds``, 300 by default).

Usage: ``python bench/bench_viz.py [--seconds 10] [--long-seconds 300]`` (results also in out/bench_viz.json).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from bench_machine import machine
from viz_procs import start_viewer, stop_viewer, wait_until
from zenoh_procs import ServiceProc, client, command, get_state

#: The two poses the robot shuttles between (m, deg) and the speed [m/s].
SHUTTLE = ([0.8, 0.5, 2.3, 0, 0, 8], [-0.8, -0.5, 1.8, 0, 0, -8])


def rss_mb() -> float:
    """Resident memory of this process [MB]."""
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


# --- the clients (child process) ---------------------------------------------------------------------------------
async def _client(url: str, seconds: float, out: dict) -> None:
    import msgspec
    import viser
    import websockets
    import zstandard

    dec = zstandard.ZstdDecompressor()
    windows = cable_frames = nbytes = 0
    async with websockets.connect(url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None) as ws:
        # the initial scene and panel arrive first: count from one second on
        await asyncio.sleep(1.0)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                raw = await asyncio.wait_for(ws.recv(), timeout=max(0.01, end - time.monotonic()))
            except TimeoutError:
                break
            size, clen = int.from_bytes(raw[:8], "little"), int.from_bytes(raw[8:16], "little")
            inner = msgspec.msgpack.decode(dec.decompress(raw[16 : 16 + clen], max_output_size=size))
            windows += 1
            nbytes += len(raw)
            if any(m.get("name") == "/robot/cables" for m in inner["messages"]):
                cable_frames += 1
    out.update(windows=windows, cable_frames=cable_frames, bytes=nbytes, seconds=seconds)


def clients_main(url: str, n: int, seconds: float) -> None:
    results = [{} for _ in range(n)]

    async def run_all() -> None:
        await asyncio.gather(*(_client(url, seconds, r) for r in results))

    asyncio.run(run_all())
    print(json.dumps(results))


def run_clients(url: str, n: int, seconds: float) -> list[dict]:
    proc = subprocess.run(
        [sys.executable, __file__, "--clients-only", url, "--n", str(n), "--seconds", str(seconds)],
        capture_output=True,
        text=True,
        timeout=seconds + 60,
        check=True,
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


# --- the viewer side ---------------------------------------------------------------------------------------------
def shuttle(session, robot_id: str, stop: threading.Event) -> None:
    """Keep the robot moving between the two SHUTTLE poses until stop is set (commands and state only: no
    telemetry kept in this process, whose memory is the viewer's)."""
    i = 0
    while not stop.is_set():
        mode = get_state(session, robot_id)[0]["mode"]
        if mode == "idle":
            command(session, robot_id, "load", {"waypoints": [SHUTTLE[i % 2]], "limits": {"v_max_lin": 0.3}})
            command(session, robot_id, "start")
            i += 1
        elif mode in ("faulted", "estopped"):
            command(session, robot_id, "reset")
        time.sleep(0.2)


def phase(viewer, url: str, n_clients: int, seconds: float) -> dict:
    f0, c0, w0 = viewer.frames, len(viewer.frame_cost_s), time.process_time()
    t0 = time.monotonic()
    clients = run_clients(url, n_clients, seconds)
    wall = time.monotonic() - t0
    cpu = time.process_time() - w0
    costs = list(viewer.frame_cost_s)[c0 - len(viewer.frame_cost_s) :] if c0 else list(viewer.frame_cost_s)
    per_client_fps = [c["cable_frames"] / c["seconds"] for c in clients]
    return {
        "clients": n_clients,
        "frames_per_s_delivered_min": min(per_client_fps),
        "frames_per_s_delivered_mean": float(np.mean(per_client_fps)),
        "kB_per_s_per_client": float(np.mean([c["bytes"] / c["seconds"] / 1e3 for c in clients])),
        "frames_drawn_per_s": (viewer.frames - f0) / wall,
        "frame_cost_ms_p50": float(np.median(costs) * 1e3) if costs else float("nan"),
        "frame_cost_ms_p99": float(np.percentile(costs, 99) * 1e3) if costs else float("nan"),
        "viewer_cpu_percent_of_one_core": 100.0 * cpu / wall,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=10.0, help="length of the 1- and 5-client phases [s]")
    ap.add_argument("--long-seconds", type=float, default=300.0, help="length of the memory run [s] (0: skip)")
    ap.add_argument("--out", type=Path, default=Path("out/bench_viz.json"))
    ap.add_argument("--clients-only", metavar="URL", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--n", type=int, default=1, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.clients_only:
        clients_main(args.clients_only, args.n, args.seconds)
        return 0

    core = ServiceProc("bench-viz").start()
    session = client(core.port)
    viewer = start_viewer(core.endpoint)
    stop = threading.Event()
    mover = threading.Thread(target=shuttle, args=(session, core.robot_id, stop), daemon=True)
    try:
        core.wait_alive(session)
        wait_until(lambda: viewer.scene is not None, 20.0, "viewer drawing")
        mover.start()
        time.sleep(2.0)
        url = viewer.url.replace("http://", "ws://")
        rss0 = rss_mb()
        one = phase(viewer, url, 1, args.seconds)
        five = phase(viewer, url, 5, args.seconds)
        poly = list(viewer.polygon_cost_s)
        memory = {"rss_mb_start": rss0}
        if args.long_seconds > 0:
            long = phase(viewer, url, 1, args.long_seconds)
            memory.update(
                rss_mb_end=rss_mb(), long_seconds=args.long_seconds, long_frames_per_s=long["frames_drawn_per_s"]
            )
    finally:
        stop.set()
        mover.join(timeout=35.0)
        stop_viewer(viewer)
        session.close()
        core.close()
    result = {
        "machine": machine(),
        "one_client": one,
        "five_clients": five,
        "polygon_cost_ms_p50": float(np.median(poly) * 1e3),
        "polygon_cost_ms_p99": float(np.percentile(poly, 99) * 1e3),
        "memory": memory,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    for name in ("one_client", "five_clients"):
        r = result[name]
        print(
            f"viewer, {r['clients']} client(s): {r['frames_per_s_delivered_mean']:.1f} frames/s delivered per client "
            f"(min {r['frames_per_s_delivered_min']:.1f}), {r['kB_per_s_per_client']:.0f} kB/s each; frame cost "
            f"p50 {r['frame_cost_ms_p50']:.2f} ms, p99 {r['frame_cost_ms_p99']:.2f} ms; viewer CPU "
            f"{r['viewer_cpu_percent_of_one_core']:.0f} % of one core"
        )
    print(f"polygon panel: p50 {result['polygon_cost_ms_p50']:.2f} ms, p99 {result['polygon_cost_ms_p99']:.2f} ms")
    mem = result["memory"]
    if "rss_mb_end" in mem:
        print(
            f"memory: {mem['rss_mb_start']:.0f} MB at start, {mem['rss_mb_end']:.0f} MB after {mem['long_seconds']:g} s"
        )
    print(f"results: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
