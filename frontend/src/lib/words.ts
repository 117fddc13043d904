// Words for states, faults and stop reasons: the console shows states in words, never by colour alone (ISA-101).

/** How much attention a state asks for: normal is calm (grey), attention is amber, alarm is red. */
export type Severity = "normal" | "attention" | "alarm";

export const MODE_WORDS: Record<string, string> = {
  idle: "Idle",
  ready: "Motion loaded",
  running: "Running",
  paused: "Paused",
  stopping: "Stopping",
  faulted: "FAULTED",
  estopped: "EMERGENCY STOPPED",
};

export function modeWords(mode: string | null | undefined): string {
  if (!mode) return "Unknown";
  return MODE_WORDS[mode] ?? mode;
}

export function modeSeverity(mode: string | null | undefined): Severity {
  if (mode === "estopped" || mode === "faulted") return "alarm";
  if (mode === "paused" || mode === "stopping") return "attention";
  return "normal";
}

export const FAULT_WORDS: Record<string, string> = {
  td_failed: "No admissible cable tensions at this pose (tension distribution failed)",
  pid_dropped: "Tracking controller output dropped",
  td_hold: "Holding the last admissible tensions",
  torque_limit: "A winch reached its torque limit",
  kinematics: "Kinematics failed (pose out of reach)",
};

export const STOP_WORDS: Record<string, string> = {
  td_failure: "stopped: no admissible tensions",
  tracking_error: "stopped: tracking error too large",
  requested: "stopped on request",
};

export function faultWords(name: string): string {
  return FAULT_WORDS[name] ?? name.replace(/_/g, " ");
}

export function stopWords(name: string): string {
  return STOP_WORDS[name] ?? name.replace(/_/g, " ");
}

export const JOB_STATE_WORDS: Record<string, string> = {
  queued: "Queued",
  dispatched: "Dispatched",
  running: "Running",
  succeeded: "Succeeded",
  failed: "FAILED",
  cancelled: "Cancelled",
  interrupted: "INTERRUPTED",
};

export function jobStateSeverity(state: string): Severity {
  if (state === "failed" || state === "interrupted") return "alarm";
  return "normal";
}

/** TD status labels of the C core; anything but "ok" is abnormal. */
export function tdSeverity(status: string | null | undefined): Severity {
  if (!status || status === "ok") return "normal";
  if (status === "degenerate") return "attention";
  return "alarm";
}

export const SEGMENT_WORDS: Record<string, string> = {
  approach: "Approach (down to the pick pose, empty)",
  lift: "Lift (up from the pick pose, with the payload)",
  transfer: "Transfer (to above the place pose, with the payload)",
  place: "Place (down to the place pose, with the payload)",
  retreat: "Retreat (up from the place pose, empty)",
};

export const SEGMENTS = ["approach", "lift", "transfer", "place", "retreat"] as const;

/** Relative "3 s ago" / "2 min ago" from milliseconds. */
export function ago(ms: number): string {
  const s = Math.max(0, Math.round(ms / 1000));
  if (s < 60) return `${s} s ago`;
  const m = Math.floor(s / 60);
  if (m < 60) return `${m} min ago`;
  return `${Math.floor(m / 60)} h ${m % 60} min ago`;
}
