// The robot's live picture: the WebSocket stream (telemetry, events) plus a 1 s poll of GET /robots/{id} for its
// liveliness and its state (valid_commands are in the state, not in the telemetry).
import { useEffect, useRef, useState } from "react";
import type { Api } from "./api/client";
import { RobotStream, streamUrl, type StreamStatus } from "./lib/stream";

export type Telemetry = Record<string, unknown> & {
  seq?: number;
  mode?: string;
  job_id?: string | null;
  progress?: number;
  segment?: number;
  payload_kg?: number;
  pose?: { desired?: number[]; actual?: number[] };
  tensions?: { commanded?: number[]; simulated?: number[]; t_min?: number[]; t_max?: number[] };
  td?: { status?: string; vertices?: number[][]; centroid?: number[] | null; margin_N?: number; tp?: number[]; nullspace?: number[][] };
  tracking_error?: { position_mm?: number; orientation_deg?: number };
  faults?: string[];
  stop_reasons?: string[];
};

export interface RobotEvent {
  at: number;
  kind: string;
  mode: string;
  detail: string;
  job_id: string | null;
  source: "robot" | "console";
}

export interface RobotView {
  telemetry: Telemetry | null;
  state: Record<string, unknown> | null;
  alive: boolean | null;
  stream: StreamStatus;
  events: RobotEvent[];
  lastSeen: number | null;
  /** bumps on every robot event, so lists can refresh */
  eventCount: number;
  log: (e: Omit<RobotEvent, "at" | "source">) => void;
  refresh: () => void;
}

const MAX_EVENTS = 300;

export function useRobot(api: Api, token: string, robotId: string): RobotView {
  const [telemetry, setTelemetry] = useState<Telemetry | null>(null);
  const [state, setState] = useState<Record<string, unknown> | null>(null);
  const [alive, setAlive] = useState<boolean | null>(null);
  const [stream, setStream] = useState<StreamStatus>({ connected: false, live: false, lastSeen: null, reconnects: 0 });
  const [events, setEvents] = useState<RobotEvent[]>([]);
  const [eventCount, setEventCount] = useState(0);
  const [tick, setTick] = useState(0);
  const latest = useRef<Telemetry | null>(null);
  const raf = useRef<number | null>(null);

  const push = (e: RobotEvent) => setEvents((old) => [e, ...old].slice(0, MAX_EVENTS));

  useEffect(() => {
    const s = new RobotStream({
      url: streamUrl("", robotId, token, window.location),
      onTelemetry: (t) => {
        latest.current = t as Telemetry;
        // one render per animation frame at most, whatever the stream's rate
        if (raf.current === null) {
          raf.current = requestAnimationFrame(() => {
            raf.current = null;
            setTelemetry(latest.current);
          });
        }
      },
      onEvent: (e) => {
        push({
          at: Date.now(),
          kind: String(e.kind ?? ""),
          mode: String(e.mode ?? ""),
          detail: String(e.detail ?? ""),
          job_id: (e.job_id as string | null) ?? null,
          source: "robot",
        });
        setEventCount((c) => c + 1);
        setTick((t) => t + 1); // re-read the state (valid_commands) at once
      },
      onStatus: setStream,
    });
    s.start();
    return () => {
      s.stop();
      if (raf.current !== null) cancelAnimationFrame(raf.current);
    };
  }, [robotId, token]);

  useEffect(() => {
    let cancelled = false;
    const poll = async () => {
      try {
        const r = await api.GET("/api/v1/robots/{robot_id}", { params: { path: { robot_id: robotId } } });
        if (cancelled) return;
        if (r.data) {
          setAlive(r.data.alive);
          setState((r.data.state as Record<string, unknown> | null) ?? null);
        } else {
          setAlive(false);
        }
      } catch {
        if (!cancelled) setAlive(false);
      }
    };
    void poll();
    const id = setInterval(poll, 1000);
    return () => {
      cancelled = true;
      clearInterval(id);
    };
  }, [api, robotId, tick]);

  return {
    telemetry,
    state,
    alive,
    stream,
    events,
    lastSeen: stream.lastSeen,
    eventCount,
    log: (e) => push({ ...e, at: Date.now(), source: "console" }),
    refresh: () => setTick((t) => t + 1),
  };
}
