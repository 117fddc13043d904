// Small geometry for the SVG plots: a linear map of a data box onto a pixel box, "nice" ticks, and the frame of
// the feasibility polygon (its vertices, centroid and, when telemetry has them, the 2m lines of the paper's Fig. 1).

export interface Box {
  x0: number;
  x1: number;
  y0: number;
  y1: number;
}

export interface Scale {
  x: (v: number) => number;
  y: (v: number) => number;
  /** pixel -> data, for clicks */
  invX: (px: number) => number;
  invY: (py: number) => number;
}

/** Data box onto pixels [pad, w-pad] x [pad, h-pad], y up. equal=true keeps one unit the same length on both axes. */
export function makeScale(d: Box, w: number, h: number, pad: number, equal = false): Scale {
  let { x0, x1, y0, y1 } = d;
  if (x1 - x0 <= 0) [x0, x1] = [x0 - 1, x0 + 1];
  if (y1 - y0 <= 0) [y0, y1] = [y0 - 1, y0 + 1];
  let sx = (w - 2 * pad) / (x1 - x0);
  let sy = (h - 2 * pad) / (y1 - y0);
  let ox = pad;
  let oy = pad;
  if (equal) {
    const s = Math.min(sx, sy);
    ox += ((w - 2 * pad) - s * (x1 - x0)) / 2;
    oy += ((h - 2 * pad) - s * (y1 - y0)) / 2;
    sx = sy = s;
  }
  return {
    x: (v) => ox + (v - x0) * sx,
    y: (v) => h - oy - (v - y0) * sy,
    invX: (px) => x0 + (px - ox) / sx,
    invY: (py) => y0 + (h - oy - py) / sy,
  };
}

export function niceTicks(lo: number, hi: number, n = 5): number[] {
  if (!(hi > lo)) return [lo];
  const raw = (hi - lo) / n;
  const mag = 10 ** Math.floor(Math.log10(raw));
  const step = [1, 2, 5, 10].map((k) => k * mag).find((s) => s >= raw) ?? raw;
  const out: number[] = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-9 * step; v += step) out.push(Math.round(v / step) * step);
  return out;
}

export function boundsOf(points: readonly (readonly number[])[], margin = 0.1): Box | null {
  if (points.length === 0) return null;
  let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
  for (const p of points) {
    const x = p[0] ?? 0, y = p[1] ?? 0;
    x0 = Math.min(x0, x); x1 = Math.max(x1, x);
    y0 = Math.min(y0, y); y1 = Math.max(y1, y);
  }
  const mx = (x1 - x0) * margin || 1, my = (y1 - y0) * margin || 1;
  return { x0: x0 - mx, x1: x1 + mx, y0: y0 - my, y1: y1 + my };
}

/**
 * The 2m lines of the polygon (paper eq. 4): cable i's tension t_i = tp_i + n_i . lambda equals t_min_i or t_max_i.
 * Each line n_i . lambda = b - tp_i is clipped to the box; returns segments [[x,y],[x,y]] with cable (0-based) and
 * bound. Rows of N that are zero give no line (that cable's tension is fixed by the wrench alone).
 */
export function boundLines(
  tp: readonly number[],
  nullspace: readonly (readonly number[])[],
  tMin: readonly number[],
  tMax: readonly number[],
  box: Box,
): { cable: number; bound: "min" | "max"; a: [number, number]; b: [number, number] }[] {
  const out: { cable: number; bound: "min" | "max"; a: [number, number]; b: [number, number] }[] = [];
  nullspace.forEach((row, i) => {
    const n1 = row[0] ?? 0, n2 = row[1] ?? 0;
    const norm = Math.hypot(n1, n2);
    if (norm < 1e-12) return;
    for (const [bound, lim] of [["min", tMin[i]], ["max", tMax[i]]] as const) {
      if (lim === undefined) continue;
      const c = lim - (tp[i] ?? 0); // n1 x + n2 y = c
      const pts: [number, number][] = [];
      if (Math.abs(n2) > 1e-12) {
        for (const x of [box.x0, box.x1]) {
          const y = (c - n1 * x) / n2;
          if (y >= box.y0 - 1e-9 && y <= box.y1 + 1e-9) pts.push([x, y]);
        }
      }
      if (Math.abs(n1) > 1e-12) {
        for (const y of [box.y0, box.y1]) {
          const x = (c - n2 * y) / n1;
          if (x >= box.x0 - 1e-9 && x <= box.x1 + 1e-9) pts.push([x, y]);
        }
      }
      if (pts.length >= 2) out.push({ cable: i, bound, a: pts[0]!, b: pts[pts.length - 1]! });
    }
  });
  return out;
}

/** Margin of a tension vector to its bounds [N]: min over cables of min(t - t_min, t_max - t). */
export function tensionMargin(t: readonly number[], tMin: readonly number[], tMax: readonly number[]): number {
  let m = Infinity;
  t.forEach((v, i) => {
    m = Math.min(m, v - (tMin[i] ?? -Infinity), (tMax[i] ?? Infinity) - v);
  });
  return m;
}
