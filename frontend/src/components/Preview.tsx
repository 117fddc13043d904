import type { PreviewResult } from "./JobForm";
import { pathSeries, weakestOf, weakestWords } from "../lib/job";
import { makeScale, niceTicks } from "../lib/plot";
import { SEGMENT_WORDS } from "../lib/words";

/** The predicted tension margin [N] of every path sample, segment after segment, and the weakest point named. */
export function Preview({ p }: { p: PreviewResult }) {
  const W = 420, H = 220, PAD = 34;
  const series = pathSeries(p.segments);
  const all = series.flatMap((s) => s.pts.map((q) => q[1]).filter((v): v is number => v !== null));
  const top = Math.max(100, ...all);
  const bottom = Math.min(0, ...all);
  const n = Math.max(1, p.segments.length);
  const s = makeScale({ x0: 0, x1: n, y0: bottom, y1: top * 1.1 }, W, H, PAD);
  const weakest = weakestOf(p.segments, p.weakest);
  return (
    <figure className="preview" data-testid="preview">
      <p className={p.feasible ? "ok-note" : "field-error"} role="status" data-testid="preview-verdict">
        {p.feasible ? "Feasible along the whole path" : "NOT feasible: see the reasons at the fields and segments"}
        {weakest ? `. Weakest point: ${weakestWords(weakest)}` : ""}
      </p>
      <svg viewBox={`0 0 ${W} ${H}`} role="img" aria-label="tension margin along the path" data-testid="preview-plot">
        <rect x={0} y={0} width={W} height={H} className="plot-bg" />
        {niceTicks(bottom, top * 1.1, 4).map((y) => (
          <g key={y}>
            <line x1={PAD} x2={W - PAD / 2} y1={s.y(y)} y2={s.y(y)} className="grid" />
            <text x={2} y={s.y(y) + 3} className="tick">{y}</text>
          </g>
        ))}
        <text x={PAD} y={12} className="tick">margin [N]</text>
        {p.segments.map((seg, k) => (
          <g key={seg.name}>
            <line x1={s.x(k)} x2={s.x(k)} y1={PAD / 2} y2={H - PAD} className="grid" />
            <text x={s.x(k + 0.5)} y={H - 8} className="tick" textAnchor="middle">{seg.name}</text>
          </g>
        ))}
        {series.map((sr) => {
          const pts = sr.pts.filter((q) => q[1] !== null);
          if (pts.length === 0) return null;
          const d = pts.map((q, i) => `${i ? "L" : "M"}${s.x(q[0])},${s.y(q[1]!)}`).join(" ");
          return <path key={sr.seg} d={d} className="margin-line" data-testid={`margin-${sr.seg}`}><title>{SEGMENT_WORDS[sr.seg] ?? sr.seg}</title></path>;
        })}
        {weakest && weakest.margin_N !== null && (
          <circle cx={s.x(p.segments.findIndex((g) => g.name === weakest.segment) + weakest.s)} cy={s.y(weakest.margin_N)} r={5} className="weakest" />
        )}
      </svg>
      <figcaption>
        Margin = smallest distance of a cable tension to its limits [N]
{` (limits ${p.t_min_N}–${p.t_max_N} N, the rated planning model)`}, along each segment (0 to 100 %).
      </figcaption>
    </figure>
  );
}
