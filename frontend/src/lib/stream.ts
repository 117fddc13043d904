// The robot's live stream (WS /api/v1/robots/{id}/stream): telemetry coalesced to ~20 Hz and every event.
// Reconnects by itself with a bounded back-off (0.5 s doubling to 5 s), so the page never needs a reload, and
// tells "offline" when the socket is closed or no telemetry came for `staleMs` (the robot stopped publishing).

export interface StreamMessage {
  type: "telemetry" | "event";
  data: Record<string, unknown>;
}

export interface SocketLike {
  onopen: ((ev: unknown) => void) | null;
  onclose: ((ev: unknown) => void) | null;
  onerror: ((ev: unknown) => void) | null;
  onmessage: ((ev: { data: unknown }) => void) | null;
  close(): void;
}

export interface StreamStatus {
  connected: boolean;
  /** telemetry arrived within staleMs */
  live: boolean;
  /** Date.now() of the last telemetry, or null */
  lastSeen: number | null;
  reconnects: number;
}

export interface StreamOptions {
  url: string;
  onTelemetry: (t: Record<string, unknown>, receivedAt: number) => void;
  onEvent: (e: Record<string, unknown>) => void;
  onStatus: (s: StreamStatus) => void;
  makeSocket?: (url: string) => SocketLike;
  now?: () => number;
  staleMs?: number;
  setTimer?: (fn: () => void, ms: number) => unknown;
  clearTimer?: (id: unknown) => void;
}

export const BACKOFF_MIN_MS = 500;
export const BACKOFF_MAX_MS = 5000;

export function nextBackoff(prev: number): number {
  return Math.min(BACKOFF_MAX_MS, prev <= 0 ? BACKOFF_MIN_MS : prev * 2);
}

export class RobotStream {
  private ws: SocketLike | null = null;
  private backoff = 0;
  private stopped = false;
  private retryTimer: unknown = null;
  private watchTimer: unknown = null;
  private status: StreamStatus = { connected: false, live: false, lastSeen: null, reconnects: 0 };
  private readonly o: Required<StreamOptions>;

  constructor(opts: StreamOptions) {
    this.o = {
      makeSocket: (u) => new WebSocket(u) as unknown as SocketLike,
      now: () => Date.now(),
      staleMs: 1500,
      setTimer: (fn, ms) => setTimeout(fn, ms),
      clearTimer: (id) => clearTimeout(id as ReturnType<typeof setTimeout>),
      ...opts,
    };
  }

  start(): void {
    this.stopped = false;
    this.open();
    this.watch();
  }

  stop(): void {
    this.stopped = true;
    if (this.retryTimer !== null) this.o.clearTimer(this.retryTimer);
    if (this.watchTimer !== null) this.o.clearTimer(this.watchTimer);
    this.retryTimer = this.watchTimer = null;
    const ws = this.ws;
    this.ws = null;
    if (ws) {
      ws.onclose = null;
      ws.close();
    }
  }

  /** Check staleness every 250 ms: telemetry older than staleMs means the robot is not publishing. */
  private watch(): void {
    this.watchTimer = this.o.setTimer(() => {
      if (this.stopped) return;
      const live = this.status.lastSeen !== null && this.o.now() - this.status.lastSeen <= this.o.staleMs;
      if (live !== this.status.live) this.set({ live });
      this.watch();
    }, 250);
  }

  private set(p: Partial<StreamStatus>): void {
    this.status = { ...this.status, ...p };
    this.o.onStatus(this.status);
  }

  private open(): void {
    if (this.stopped) return;
    let ws: SocketLike;
    try {
      ws = this.o.makeSocket(this.o.url);
    } catch {
      this.retry();
      return;
    }
    this.ws = ws;
    ws.onopen = () => {
      this.backoff = 0;
      this.set({ connected: true });
    };
    ws.onmessage = (ev) => this.handle(ev.data);
    ws.onerror = () => undefined; // the close that follows does the work
    ws.onclose = () => {
      if (this.ws !== ws) return;
      this.ws = null;
      this.set({ connected: false, live: false });
      this.retry();
    };
  }

  private retry(): void {
    if (this.stopped) return;
    this.backoff = nextBackoff(this.backoff);
    this.set({ reconnects: this.status.reconnects + 1 });
    this.retryTimer = this.o.setTimer(() => {
      this.retryTimer = null;
      this.open();
    }, this.backoff);
  }

  private handle(raw: unknown): void {
    if (typeof raw !== "string") return;
    let msg: StreamMessage;
    try {
      msg = JSON.parse(raw) as StreamMessage;
    } catch {
      return;
    }
    if (!msg || typeof msg !== "object" || !msg.data) return;
    if (msg.type === "telemetry") {
      const at = this.o.now();
      this.o.onTelemetry(msg.data, at);
      if (!this.status.live || this.status.lastSeen === null || at - this.status.lastSeen > 200) {
        this.set({ live: true, lastSeen: at });
      } else {
        this.status = { ...this.status, lastSeen: at }; // no re-render for every frame just for lastSeen
      }
    } else if (msg.type === "event") {
      this.o.onEvent(msg.data);
    }
  }
}

/** ws:// or wss:// URL of a robot's stream for an http(s) API base ("" = this page's origin). */
export function streamUrl(apiBase: string, robotId: string, token: string, loc: { protocol: string; host: string }): string {
  const base = apiBase || `${loc.protocol}//${loc.host}`;
  const wsBase = base.replace(/^http/, "ws");
  return `${wsBase}/api/v1/robots/${encodeURIComponent(robotId)}/stream?token=${encodeURIComponent(token)}`;
}
