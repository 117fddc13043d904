import { describe, expect, it } from "vitest";
import { placeErrors, errorText } from "./errors";
import { commandDenial, denial, grantsForRole } from "./permissions";
import { RobotStream, nextBackoff, streamUrl, type SocketLike } from "./stream";
import { boundLines, makeScale, niceTicks, tensionMargin } from "./plot";
import { newClientRef, pathSeries, toBody, defaultJob, weakestOf, weakestWords } from "./job";
import { modeSeverity, modeWords, faultWords, ago } from "./words";

describe("errors go to their field or segment", () => {
  it("places field, segment and general errors", () => {
    const p = placeErrors([
      { error_type: "validation_error", error_description: "Input should be less than or equal to 1000",
        error_references: [{ reference_key: "field", reference_value: "payload_kg" }] },
      { error_type: "validation_error", error_description: "missing",
        error_references: [{ reference_key: "field", reference_value: "body.pick.z" }] },
      { error_type: "infeasible_tensions", error_description: "lift segment at x=3.5: no admissible tensions",
        error_references: [{ reference_key: "segment", reference_value: "lift" }, { reference_key: "fraction", reference_value: "0.0" }],
        hint: "at most about 185 kg is feasible at this pose" },
      { error_type: "rate_limited", error_description: "too many writes" },
    ]);
    expect(p.fields["payload_kg"]).toEqual(["Input should be less than or equal to 1000"]);
    expect(p.fields["pick.z"]).toEqual(["missing"]);
    expect(p.segments["lift"]?.[0]).toContain("At most about 185 kg");
    expect(p.general).toEqual(["too many writes"]);
  });
  it("joins description and hint", () => {
    expect(errorText({ error_type: "x", error_description: "a", hint: "b" })).toBe("a. B");
  });
});

describe("permissions", () => {
  it("a viewer may read but not stop, with the role needed", () => {
    const g = grantsForRole("viewer");
    expect(denial(g, "read")).toBeNull();
    expect(denial(g, "robot_stop")).toBe("needs the integrator role (signed in as viewer)");
    expect(commandDenial(g, "estop", null, null, true)).toContain("integrator");
  });
  it("an integrator may stop but not reset", () => {
    const g = grantsForRole("integrator");
    expect(commandDenial(g, "estop", ["estop"], "running", true)).toBeNull();
    expect(commandDenial(g, "reset", ["reset"], "estopped", true)).toBe("needs the operator role (signed in as integrator)");
  });
  it("the mode's valid commands gate an operator", () => {
    const g = grantsForRole("operator");
    expect(commandDenial(g, "reset", ["reset", "estop"], "estopped", true)).toBeNull();
    expect(commandDenial(g, "resume", ["reset", "estop"], "estopped", true)).toBe("not possible while estopped");
    expect(commandDenial(g, "home", ["home"], "idle", false)).toBe("robot offline");
  });
  it("uses the service's permission list when given", () => {
    expect(denial(grantsForRole("viewer", ["read", "robot_stop"]), "robot_stop")).toBeNull();
  });
});

class FakeSocket implements SocketLike {
  onopen: ((ev: unknown) => void) | null = null;
  onclose: ((ev: unknown) => void) | null = null;
  onerror: ((ev: unknown) => void) | null = null;
  onmessage: ((ev: { data: unknown }) => void) | null = null;
  closed = false;
  close() { this.closed = true; }
}

describe("the robot stream", () => {
  it("backs off 0.5 s doubling to 5 s", () => {
    const seq = [0];
    for (let i = 0; i < 6; i++) seq.push(nextBackoff(seq[seq.length - 1]!));
    expect(seq.slice(1)).toEqual([500, 1000, 2000, 4000, 5000, 5000]);
  });
  it("goes stale without telemetry and reconnects after a close", () => {
    let now = 0;
    const timers: { at: number; fn: () => void }[] = [];
    const sockets: FakeSocket[] = [];
    const statuses: { connected: boolean; live: boolean }[] = [];
    const tele: unknown[] = [];
    const s = new RobotStream({
      url: "ws://x", staleMs: 1500, now: () => now,
      makeSocket: () => { const f = new FakeSocket(); sockets.push(f); return f; },
      setTimer: (fn, ms) => { timers.push({ at: now + ms, fn }); return timers.length; },
      clearTimer: () => undefined,
      onTelemetry: (t) => tele.push(t), onEvent: () => undefined,
      onStatus: (st) => statuses.push({ connected: st.connected, live: st.live }),
    });
    const advance = (ms: number) => {
      const end = now + ms;
      for (;;) {
        timers.sort((a, b) => a.at - b.at);
        const t = timers[0];
        if (!t || t.at > end) break;
        timers.shift(); now = t.at; t.fn();
      }
      now = end;
    };
    s.start();
    sockets[0]!.onopen?.({});
    sockets[0]!.onmessage?.({ data: JSON.stringify({ type: "telemetry", data: { seq: 1, mode: "idle" } }) });
    expect(tele).toHaveLength(1);
    expect(statuses.at(-1)).toEqual({ connected: true, live: true });
    advance(2000);
    expect(statuses.at(-1)).toEqual({ connected: true, live: false });
    sockets[0]!.onclose?.({});
    expect(statuses.at(-1)?.connected).toBe(false);
    advance(499);
    expect(sockets).toHaveLength(1);
    advance(1);
    expect(sockets).toHaveLength(2);
    sockets[1]!.onopen?.({});
    sockets[1]!.onmessage?.({ data: "not json" });
    sockets[1]!.onmessage?.({ data: JSON.stringify({ type: "telemetry", data: { seq: 2 } }) });
    expect(statuses.at(-1)).toEqual({ connected: true, live: true });
    s.stop();
    expect(sockets[1]!.closed).toBe(true);
  });
  it("builds the stream URL from the page origin or a base", () => {
    expect(streamUrl("", "cogiro-1", "cspr_a/b", { protocol: "http:", host: "127.0.0.1:8000" }))
      .toBe("ws://127.0.0.1:8000/api/v1/robots/cogiro-1/stream?token=cspr_a%2Fb");
    expect(streamUrl("https://h:1", "r", "t", { protocol: "http:", host: "x" })).toBe("wss://h:1/api/v1/robots/r/stream?token=t");
  });
});

describe("plots", () => {
  it("maps a box with y up and inverts it", () => {
    const s = makeScale({ x0: 0, x1: 10, y0: 0, y1: 5 }, 120, 70, 10);
    expect(s.x(0)).toBe(10);
    expect(s.y(0)).toBe(60);
    expect(s.y(5)).toBe(10);
    expect(s.invX(s.x(3.3))).toBeCloseTo(3.3);
    expect(s.invY(s.y(4.1))).toBeCloseTo(4.1);
  });
  it("nice ticks", () => {
    expect(niceTicks(0, 1000, 5)).toEqual([0, 200, 400, 600, 800, 1000]);
  });
  it("bound lines satisfy n.lambda = b - tp on the box edges", () => {
    const tp = [500, 600];
    const N = [[1, 0], [0.6, 0.8]];
    const lines = boundLines(tp, N, [100, 100], [1000, 1000], { x0: -1000, x1: 1000, y0: -1000, y1: 1000 });
    expect(lines).toHaveLength(4);
    for (const l of lines) {
      const n = N[l.cable]!;
      const c = (l.bound === "min" ? 100 : 1000) - tp[l.cable]!;
      for (const p of [l.a, l.b]) expect(n[0]! * p[0] + n[1]! * p[1]).toBeCloseTo(c, 6);
    }
    expect(boundLines([1], [[0, 0]], [0], [2], { x0: 0, x1: 1, y0: 0, y1: 1 })).toEqual([]);
  });
  it("tension margin", () => {
    expect(tensionMargin([150, 900], [100, 100], [1000, 1000])).toBe(50);
  });
});

describe("job form", () => {
  it("client reference matches the service's pattern and differs each time", () => {
    const a = newClientRef(new Date("2026-12-17T02:30:00.123Z"), () => 0.5);
    expect(a).toBe("console-20261217T023000Z-8000");
    expect(a).toMatch(/^[A-Za-z0-9][A-Za-z0-9._:-]{0,63}$/);
    expect(newClientRef()).not.toBe(newClientRef());
  });
  it("empty numbers become null so the service names the field", () => {
    const f = defaultJob("cogiro-1");
    f.pick.z = Number.NaN;
    const b = toBody(f) as { pick: { z: unknown }; payload_kg: unknown };
    expect(b.pick.z).toBeNull();
    expect(b.payload_kg).toBe(30);
  });
  it("finds and names the weakest sample", () => {
    const segs = [
      { name: "approach", payload_kg: 0, samples: [{ s: 0, pose: [0, 0, 2, 0, 0, 0], margin_N: 900, cable: 1, td_status: "ok" }] },
      { name: "lift", payload_kg: 30, samples: [{ s: 0.5, pose: [0.5, 0.2, 1.62, 0, 0, 0], margin_N: 812.4, cable: 3, td_status: "ok" }] },
    ];
    const w = weakestOf(segs)!;
    expect(w.segment).toBe("lift");
    expect(weakestWords(w)).toBe("lift at 50 % (x 0.50 y 0.20 z 1.62 m): cable 3, margin 812 N");
    expect(pathSeries(segs)[1]!.pts[0]).toEqual([1.5, 812.4]);
  });
});

describe("words", () => {
  it("states in words with a severity", () => {
    expect(modeWords("estopped")).toBe("EMERGENCY STOPPED");
    expect(modeSeverity("estopped")).toBe("alarm");
    expect(modeSeverity("running")).toBe("normal");
    expect(faultWords("td_hold")).toContain("last admissible");
    expect(ago(75_000)).toBe("1 min ago");
  });
});
