// The job form's model: the values an operator types (m, deg, kg, m/s, s) and the JobCreate body they become.

export interface PoseForm {
  x: number;
  y: number;
  z: number;
  rx: number;
  ry: number;
  rz: number;
}

export interface JobForm {
  client_ref: string;
  robot_id: string;
  pick: PoseForm;
  place: PoseForm;
  payload_kg: number;
  approach_height_m: number;
  lift_height_m: number;
  retreat_height_m: number;
  speed_m_s: number;
  dwell_s: number;
  priority: number;
}

/** A client reference unique enough for a console: "console-" + UTC time to the second + 4 random hex digits. */
export function newClientRef(now: Date = new Date(), rnd: () => number = Math.random): string {
  const t = now.toISOString().replace(/[-:]/g, "").replace(/\.\d+Z$/, "Z");
  const r = Math.floor(rnd() * 0x10000).toString(16).padStart(4, "0");
  return `console-${t}-${r}`;
}

export function defaultJob(robotId: string): JobForm {
  return {
    client_ref: newClientRef(),
    robot_id: robotId,
    pick: { x: 0.5, y: 0.2, z: 1.5, rx: 0, ry: 0, rz: 0 },
    place: { x: -0.5, y: 0.0, z: 1.5, rx: 0, ry: 0, rz: 0 },
    payload_kg: 30,
    approach_height_m: 0.3,
    lift_height_m: 0.3,
    retreat_height_m: 0.3,
    speed_m_s: 0.3,
    dwell_s: 0.5,
    priority: 0,
  };
}

/** The request body. Numbers the operator left empty (NaN) are sent as null so the service names the field. */
export function toBody(f: JobForm): Record<string, unknown> {
  const num = (v: number) => (Number.isFinite(v) ? v : null);
  const pose = (p: PoseForm) => ({ x: num(p.x), y: num(p.y), z: num(p.z), rx: num(p.rx), ry: num(p.ry), rz: num(p.rz) });
  return {
    client_ref: f.client_ref,
    robot_id: f.robot_id,
    pick: pose(f.pick),
    place: pose(f.place),
    payload_kg: num(f.payload_kg),
    approach_height_m: num(f.approach_height_m),
    lift_height_m: num(f.lift_height_m),
    retreat_height_m: num(f.retreat_height_m),
    speed_m_s: num(f.speed_m_s),
    dwell_s: num(f.dwell_s),
    priority: num(f.priority),
  };
}

// --- the preview (POST /api/v1/jobs/validate) -------------------------------------------------------------------

export interface PreviewSample {
  s: number;
  pose: number[];
  margin_N: number | null;
  cable: number | null;
  td_status: string | null;
}

export interface PreviewSegment {
  name: string;
  payload_kg: number;
  samples: PreviewSample[];
}

export interface Weakest {
  segment: string;
  s: number;
  pose: number[];
  cable: number | null;
  margin_N: number | null;
}

/** The path's weakest sample, as the service names it, or found here from the samples when it does not. */
export function weakestOf(segments: readonly PreviewSegment[], given?: Weakest | null): Weakest | null {
  if (given) return given;
  let best: Weakest | null = null;
  for (const seg of segments) {
    for (const smp of seg.samples) {
      if (smp.margin_N === null) continue;
      if (!best || best.margin_N === null || smp.margin_N < best.margin_N) {
        best = { segment: seg.name, s: smp.s, pose: smp.pose, cable: smp.cable, margin_N: smp.margin_N };
      }
    }
  }
  return best;
}

/** "lift at 40 % (x 0.50 y 0.20 z 1.62 m): cable 3, margin 812 N" */
export function weakestWords(w: Weakest): string {
  const p = w.pose;
  const where = p.length >= 3 ? ` (x ${p[0]!.toFixed(2)} y ${p[1]!.toFixed(2)} z ${p[2]!.toFixed(2)} m)` : "";
  const cable = w.cable !== null ? `cable ${w.cable}` : "no cable";
  const margin = w.margin_N !== null ? `margin ${Math.round(w.margin_N)} N` : "infeasible";
  return `${w.segment} at ${Math.round(w.s * 100)} %${where}: ${cable}, ${margin}`;
}

/**
 * One x axis for the whole path: segment k's samples at k + s, so the margin profile reads left to right in the
 * order the robot moves.
 */
export function pathSeries(segments: readonly PreviewSegment[]): { seg: string; pts: [number, number | null][] }[] {
  return segments.map((seg, k) => ({ seg: seg.name, pts: seg.samples.map((s) => [k + s.s, s.margin_N] as [number, number | null]) }));
}
