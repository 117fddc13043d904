"""The warm start's replayed walk (td_centroid_walk.c, confirm_previous) gives exactly what the walk gives.

Along a trajectory the centroid TD replays the previous call's walk on its stored lines instead of walking again,
and must return the same bits. Each tick is solved twice from the same previous polygon: once with the whole warm
start (the replay, where accepted) and once with only its first vertex (a warm start of one pair: never replayed,
the walk runs from that same first vertex). Where the first vertex is the remembered one, the two results must be
identical to the byte: tensions, vertices, lines, iterations.
"""

from __future__ import annotations

import struct

import cspr
import numpy as np
from cspr.tension_distribution import new_warm_start

DT = 5e-4  # [s] the 2 kHz tick


def trajectory(k: int) -> np.ndarray:
    """A smooth path through the central workspace at about 0.5 m/s [m, rad]."""
    s = np.arange(k) * DT
    w = 2 * np.pi / 4.0  # one loop in 4 s: the polygon's lines change now and then along it
    return np.column_stack(
        [
            3.0 * np.sin(w * s),
            2.0 * np.sin(2 * w * s),
            2.0 + 0.8 * np.sin(3 * w * s),
            np.radians(5) * np.sin(w * s),
            np.radians(5) * np.cos(w * s),
            np.radians(10) * np.sin(0.5 * w * s),
        ]
    )


def test_replayed_walk_is_bit_identical_to_the_walk() -> None:
    robot = cspr.Robot.load("cogiro")
    warm = new_warm_start()
    compared = changed = 0
    for pose in trajectory(8000):
        W, f = robot.wrench_matrix(pose), robot.static_wrench(pose)
        n_prev = struct.unpack_from("<i", warm, 0)[0]
        first_prev = struct.unpack_from("<2i", warm, 4)
        single = bytearray(warm)
        struct.pack_into("<i", single, 0, min(n_prev, 1))  # only the first remembered vertex: the walk from it
        walk = cspr.distribute(W, f, 100.0, 5000.0, warm_start=single)
        prev_lines = bytes(warm)
        replay = cspr.distribute(W, f, 100.0, 5000.0, warm_start=warm)
        assert replay.status == walk.status
        if n_prev >= 3 and tuple(replay.vertex_lines[0]) == first_prev:
            compared += 1
            changed += bytes(warm) != prev_lines
            assert replay.tensions.tobytes() == walk.tensions.tobytes()
            assert replay.vertices.tobytes() == walk.vertices.tobytes()
            np.testing.assert_array_equal(replay.vertex_lines, walk.vertex_lines)
            assert replay.iterations == walk.iterations and replay.warm_started and walk.warm_started
    # not vacuous: nearly every tick compared, and the polygon's lines did change along the way (walked, not replayed)
    assert compared > 7500
    assert changed > 0


def _warm_bytes(pairs: list[tuple[int, int]]) -> bytearray:
    buf = new_warm_start()
    struct.pack_into("<i", buf, 0, len(pairs))
    for i, (p, q) in enumerate(pairs):
        struct.pack_into("<2i", buf, 4 + 8 * i, p, q)
    return buf


def test_a_tampered_warm_start_never_changes_the_polygon() -> None:
    # a warm start is caller-owned bytes: whatever it holds, the replay may only accept what the walk would find.
    # Each mutation of a correct warm start (the chain twice round, reversed, rotated, a vertex dropped, a pair's
    # lines swapped, a foreign line) must give the cold solve's polygon: the same status, tensions to 1e-9 N
    robot = cspr.Robot.load("cogiro")
    rng = np.random.default_rng(7)
    tried = 0
    for pose in trajectory(8000)[::40]:
        W, f = robot.wrench_matrix(pose), robot.static_wrench(pose)
        cold = cspr.distribute(W, f, 100.0, 5000.0)
        if cold.status != "ok":
            continue
        pairs = [tuple(int(x) for x in row) for row in cold.vertex_lines]
        q = len(pairs)
        mutations = [
            pairs + pairs if 2 * q <= 16 else pairs,
            pairs[::-1],
            pairs[1:] + pairs[:1],
            pairs[:-1],
            [(pairs[0][1], pairs[0][0]), *pairs[1:]],
            [*pairs[:1], (pairs[1][0], int(rng.integers(0, 16))), *pairs[2:]],
        ]
        for m in mutations:
            r = cspr.distribute(W, f, 100.0, 5000.0, warm_start=_warm_bytes(m))
            assert r.status == cold.status
            assert np.max(np.abs(r.tensions - cold.tensions)) <= 1e-9
            assert r.n_vertices == cold.n_vertices
            tried += 1
    assert tried > 1000
