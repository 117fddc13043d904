import type { RobotView, Telemetry } from "../useRobot";
import { boundLines, boundsOf, makeScale, niceTicks, type Box } from "../lib/plot";
import { faultWords, modeSeverity, modeWords, stopWords, tdSeverity } from "../lib/words";
import { fmt, StateBadge } from "./common";

const DEG = 180 / Math.PI;

export function modeOf(r: RobotView): string | null {
  const t = r.telemetry?.mode;
  if (r.stream.live && typeof t === "string") return t;
  const s = r.state?.mode;
  return typeof s === "string" ? s : (t ?? null);
}

export function RobotPanel({ robot, controls }: { robot: RobotView; controls: React.ReactNode }) {
  const t = robot.telemetry;
  const mode = modeOf(robot);
  const valid = (robot.state?.valid_commands as string[] | undefined) ?? [];
  const faults = t?.faults ?? (robot.state?.faults as string[] | undefined) ?? [];
  const stops = t?.stop_reasons ?? (robot.state?.stop_reasons as string[] | undefined) ?? [];
  const seg = t?.segment;
  return (
    // data-seq / data-wall-time: the telemetry message on screen (bench/bench_console.py measures bus -> page lag)
    <section className="robot-grid" aria-label="Robot" data-seq={t?.seq} data-wall-time={t?.wall_time as number | undefined}>
      <div className="panel">
        <h2>Robot state</h2>
        <div className="kv">
          <span>Mode</span>
          <span data-testid="robot-mode">
            <StateBadge text={modeWords(mode)} severity={modeSeverity(mode)} label="Mode" />
          </span>
          <span>Allows</span>
          <span data-testid="valid-commands">{valid.length ? valid.join(", ") : "—"}</span>
          <span>Faults</span>
          <span data-testid="faults">
            {faults.length === 0 ? "none" : faults.map((f) => <div key={f} className="sev-alarm-text">{faultWords(f)}</div>)}
          </span>
          <span>Stop reasons</span>
          <span data-testid="stop-reasons">
            {stops.length === 0 ? "none" : stops.map((s) => <div key={s} className="sev-attention-text">{stopWords(s)}</div>)}
          </span>
        </div>
        <div className="controls">{controls}</div>
      </div>
      <div className="panel">
        <h2>Current job</h2>
        <CurrentJob t={t} seg={seg} />
        <h3>Pose (actual)</h3>
        <Pose p={t?.pose?.actual} />
        <div className="kv">
          <span>Tracking error</span>
          <span data-testid="tracking-error">
            {fmt(t?.tracking_error?.position_mm, 2)} mm, {fmt(t?.tracking_error?.orientation_deg, 3)}°
          </span>
          <span>Tension distribution</span>
          <span data-testid="td-status">
            <StateBadge text={t?.td?.status ?? "—"} severity={tdSeverity(t?.td?.status)} /> margin{" "}
            <b data-testid="td-margin">{fmt(t?.td?.margin_N, 0)}</b> N
          </span>
        </div>
      </div>
      <div className="panel">
        <h2>Cable tensions</h2>
        <Tensions t={t} />
      </div>
      <div className="panel">
        <h2>Feasibility polygon</h2>
        <Polygon t={t} />
      </div>
    </section>
  );
}

function CurrentJob({ t, seg }: { t: Telemetry | null; seg: number | undefined }) {
  if (!t?.job_id) return <p data-testid="current-job">No job on the robot</p>;
  const [job, leg] = String(t.job_id).split(".");
  return (
    <div className="kv" data-testid="current-job">
      <span>Job</span>
      <span>
        {job}
        {leg !== undefined ? ` (motion ${Number(leg) + 1})` : ""}
      </span>
      <span>Segment</span>
      <span>{seg !== undefined ? `${seg + 1} of this motion` : "—"}</span>
      <span>Progress</span>
      <span>
        <progress max={1} value={t.progress ?? 0} aria-label="Motion progress" /> {Math.round((t.progress ?? 0) * 100)} %
      </span>
      <span>Payload</span>
      <span>{fmt(t.payload_kg, 1)} kg</span>
    </div>
  );
}

function Pose({ p }: { p: number[] | undefined }) {
  const v = (i: number, deg: boolean) => (p && p[i] !== undefined ? (deg ? p[i]! * DEG : p[i]!) : undefined);
  return (
    <table className="pose" data-testid="pose">
      <thead>
        <tr>
          <th>x [m]</th><th>y [m]</th><th>z [m]</th><th>rx [°]</th><th>ry [°]</th><th>rz [°]</th>
        </tr>
      </thead>
      <tbody>
        <tr>
          <td>{fmt(v(0, false), 3)}</td><td>{fmt(v(1, false), 3)}</td><td>{fmt(v(2, false), 3)}</td>
          <td>{fmt(v(3, true), 2)}</td><td>{fmt(v(4, true), 2)}</td><td>{fmt(v(5, true), 2)}</td>
        </tr>
      </tbody>
    </table>
  );
}

/** One horizontal bar per cable from 0 to t_max, the admissible band [t_min, t_max] drawn behind it. */
function Tensions({ t }: { t: Telemetry | null }) {
  const tc = t?.tensions?.commanded ?? [];
  const lo = t?.tensions?.t_min ?? [];
  const hi = t?.tensions?.t_max ?? [];
  if (tc.length === 0) return <p>No telemetry</p>;
  const top = Math.max(...hi, ...tc, 1);
  const W = 100;
  return (
    <ul className="tensions" data-testid="tensions">
      {tc.map((v, i) => {
        const mn = lo[i] ?? 0, mx = hi[i] ?? top;
        const near = Math.min(v - mn, mx - v) < 0.05 * (mx - mn);
        const out = v < mn || v > mx;
        const sev = out ? "alarm" : near ? "attention" : "normal";
        return (
          <li key={i} className={`tension sev-${sev}`}>
            <span className="cable">cable {i + 1}</span>
            <svg viewBox={`0 0 ${W} 10`} preserveAspectRatio="none" role="img" aria-label={`cable ${i + 1}: ${v.toFixed(0)} N, limits ${mn.toFixed(0)} to ${mx.toFixed(0)} N`}>
              <rect x={0} y={0} width={W} height={10} className="bar-bg" />
              <rect x={(mn / top) * W} y={0} width={((mx - mn) / top) * W} height={10} className="bar-band" />
              <rect x={0} y={2} width={(Math.max(0, v) / top) * W} height={6} className="bar-value" />
            </svg>
            <span className="value" data-testid={`tension-${i + 1}`}>
              {v.toFixed(0)} N{out ? " OUT OF LIMITS" : near ? " near limit" : ""}
            </span>
          </li>
        );
      })}
      <li className="tension-scale">
        limits {Math.min(...lo).toFixed(0)}–{Math.max(...hi).toFixed(0)} N; bar scale 0–{top.toFixed(0)} N
      </li>
    </ul>
  );
}

/**
 * The polygon of admissible tensions in the nullspace plane (lambda_1, lambda_2 in N), as in the paper's Fig. 1:
 * its vertices and the centroid the controller applies; the 2m lines t_i = t_min/t_max when telemetry has tp and
 * the nullspace basis.
 */
function Polygon({ t }: { t: Telemetry | null }) {
  const verts = t?.td?.vertices ?? [];
  const c = t?.td?.centroid ?? null;
  const W = 320, H = 260, PAD = 30;
  if (verts.length === 0) {
    return (
      <p data-testid="polygon-empty" className={t ? "sev-alarm-text" : undefined}>
        {t ? `No polygon this tick (TD status ${t.td?.status ?? "unknown"})` : "No telemetry"}
      </p>
    );
  }
  const box: Box = boundsOf(verts, 0.25)!;
  const s = makeScale(box, W, H, PAD, true);
  const d = verts.map((v, i) => `${i ? "L" : "M"}${s.x(v[0]!)},${s.y(v[1]!)}`).join(" ") + " Z";
  const lines =
    t?.td?.tp && t.td.nullspace && t.tensions?.t_min && t.tensions.t_max
      ? boundLines(t.td.tp, t.td.nullspace, t.tensions.t_min, t.tensions.t_max, box)
      : [];
  return (
    <figure className="polygon">
      <svg viewBox={`0 0 ${W} ${H}`} role="img" aria-label={`feasibility polygon with ${verts.length} vertices`} data-testid="polygon">
        <rect x={0} y={0} width={W} height={H} className="plot-bg" />
        {niceTicks(box.x0, box.x1, 4).map((x) => (
          <g key={`x${x}`}>
            <line x1={s.x(x)} x2={s.x(x)} y1={PAD / 2} y2={H - PAD / 2} className="grid" />
            <text x={s.x(x)} y={H - 4} className="tick" textAnchor="middle">{x}</text>
          </g>
        ))}
        {niceTicks(box.y0, box.y1, 4).map((y) => (
          <g key={`y${y}`}>
            <line x1={PAD / 2} x2={W - PAD / 2} y1={s.y(y)} y2={s.y(y)} className="grid" />
            <text x={2} y={s.y(y) + 3} className="tick">{y}</text>
          </g>
        ))}
        {lines.map((l, i) => (
          <line key={i} x1={s.x(l.a[0])} y1={s.y(l.a[1])} x2={s.x(l.b[0])} y2={s.y(l.b[1])} className={`bound bound-${l.bound}`}>
            <title>{`cable ${l.cable + 1} at t_${l.bound}`}</title>
          </line>
        ))}
        <path d={d} className="poly" />
        {verts.map((v, i) => (
          <circle key={i} cx={s.x(v[0]!)} cy={s.y(v[1]!)} r={3} className="vertex" />
        ))}
        {c && <circle cx={s.x(c[0]!)} cy={s.y(c[1]!)} r={5} className="centroid" data-testid="centroid" />}
      </svg>
      <figcaption>
        {verts.length} vertices; centroid λ = ({fmt(c?.[0], 0)}, {fmt(c?.[1], 0)}) N
        {lines.length > 0 ? `; ${lines.length} bound lines (dashed: t_max)` : ""}. Axes λ₁, λ₂ [N].
      </figcaption>
    </figure>
  );
}
