import type { ReactElement } from "react";
import type { Workspace } from "../api/client";
import type { PoseForm } from "../lib/job";
import { makeScale, niceTicks } from "../lib/plot";

/**
 * Top view (x right, y up, m) of the static wrench-feasible grid at one height for the chosen payload (GET
 * .../workspace), with the pick (P) and place (Q) points; a click sets the selected one. Keyboard users type the
 * coordinates in the form.
 */
export function WorkspaceMap(props: { ws: Workspace | null; pick: PoseForm; place: PoseForm; onClick: (x: number, y: number) => void }) {
  const { ws, pick, place } = props;
  const W = 420, H = 320, PAD = 28;
  if (!ws) return <p>Loading the workspace…</p>;
  const xs = ws.xs, ys = ws.ys;
  const box = { x0: xs[0]!, x1: xs[xs.length - 1]!, y0: ys[0]!, y1: ys[ys.length - 1]! };
  const s = makeScale(box, W, H, PAD, true);
  const dx = xs.length > 1 ? (xs[1]! - xs[0]!) : 1, dy = ys.length > 1 ? (ys[1]! - ys[0]!) : 1;
  const cells: ReactElement[] = [];
  ws.feasible.forEach((row, j) => {
    for (let i = 0; i < row.length; i++) {
      if (row.charCodeAt(i) !== 49) continue;
      const x = xs[i]!, y = ys[j]!;
      cells.push(
        <rect key={`${i}-${j}`} x={s.x(x - dx / 2)} y={s.y(y + dy / 2)} width={s.x(x + dx / 2) - s.x(x - dx / 2)}
          height={s.y(y - dy / 2) - s.y(y + dy / 2)} className="ws-cell" shapeRendering="crispEdges" />,
      );
    }
  });
  const click = (e: React.MouseEvent<SVGSVGElement>) => {
    const r = e.currentTarget.getBoundingClientRect();
    const px = ((e.clientX - r.left) / r.width) * W, py = ((e.clientY - r.top) / r.height) * H;
    const x = s.invX(px), y = s.invY(py);
    if (x >= box.x0 && x <= box.x1 && y >= box.y0 && y <= box.y1) props.onClick(x, y);
  };
  const pt = (p: PoseForm, label: string, cls: string, dy: number) =>
    Number.isFinite(p.x) && Number.isFinite(p.y) ? (
      <g className={cls}>
        <circle cx={s.x(p.x)} cy={s.y(p.y)} r={6} />
        <text x={s.x(p.x) + 8} y={s.y(p.y) + dy}>{label}</text>
      </g>
    ) : null;
  return (
    <figure className="workspace">
      <svg viewBox={`0 0 ${W} ${H}`} onClick={click} data-testid="workspace-map" role="img"
        aria-label={`workspace top view at z ${ws.z_m} m with ${ws.payload_kg} kg: ${Math.round(ws.feasible_fraction * 100)} % feasible`}>
        <rect x={s.x(box.x0)} y={s.y(box.y1)} width={s.x(box.x1) - s.x(box.x0)} height={s.y(box.y0) - s.y(box.y1)} className="ws-bg" />
        {cells}
        {niceTicks(box.x0, box.x1, 6).map((x) => (
          <text key={`x${x}`} x={s.x(x)} y={H - 6} className="tick" textAnchor="middle">{x}</text>
        ))}
        {niceTicks(box.y0, box.y1, 4).map((y) => (
          <text key={`y${y}`} x={4} y={s.y(y) + 3} className="tick">{y}</text>
        ))}
        {pt(pick, "pick", "pt-pick", -8)}
        {pt(place, "place", "pt-place", 16)}
      </svg>
      <figcaption>
        Shaded: statically feasible at z = {ws.z_m} m with {ws.payload_kg} kg ({Math.round(ws.feasible_fraction * 100)} % of the
        grid; rated limits {ws.tension_limits_newton.join("–")} N; cable lengths not checked). x, y in m.
      </figcaption>
    </figure>
  );
}
