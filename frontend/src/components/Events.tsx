import { useEffect, useState } from "react";
import type { Api } from "../api/client";
import type { RobotEvent } from "../useRobot";
import { JOB_STATE_WORDS } from "../lib/words";

/** Robot events an operator must look at: a fault, a lost link, a motion lost by a control-service restart. */
const ALARM_KINDS = new Set(["fault", "link_lost", "motion_lost"]);

interface Row {
  at: number;
  source: string;
  kind: string;
  mode: string;
  job: string;
  detail: string;
  alarm: boolean;
}

/**
 * One log of what happened, newest first: the robot's events from the stream, the console's own actions and the
 * jobs' state transitions (the 50 newest jobs of this robot, re-read every 2 s).
 */
export function Events({ api, robotId, events }: { api: Api; robotId: string; events: RobotEvent[] }) {
  const [jobRows, setJobRows] = useState<Row[]>([]);
  useEffect(() => {
    let cancelled = false;
    const load = async () => {
      const r = await api.GET("/api/v1/jobs", { params: { query: { robot_id: robotId, limit: 50 } } });
      if (cancelled || !r.data) return;
      setJobRows(
        r.data.items.flatMap((j) =>
          j.transitions.map((t) => ({
            at: Date.parse(t.at),
            source: "job",
            kind: JOB_STATE_WORDS[t.to_state] ?? t.to_state,
            mode: "",
            job: `${j.id} (${j.client_ref})`,
            detail: t.reason,
            alarm: t.to_state === "failed" || t.to_state === "interrupted",
          })),
        ),
      );
    };
    void load().catch(() => undefined);
    const id = setInterval(() => void load().catch(() => undefined), 2000);
    return () => {
      cancelled = true;
      clearInterval(id);
    };
  }, [api, robotId]);
  const rows: Row[] = [
    ...events.map((e) => ({
      at: e.at,
      source: e.source,
      kind: e.kind,
      mode: e.mode,
      job: e.job_id ?? "",
      detail: e.detail,
      alarm: ALARM_KINDS.has(e.kind) || e.mode === "estopped" || e.mode === "faulted",
    })),
    ...jobRows,
  ].sort((a, b) => b.at - a.at);
  return (
    <section className="panel" aria-label="Events">
      <h2>Events</h2>
      <p className="muted">The robot's events (since this page opened), the console's actions and the jobs' transitions.</p>
      <table className="jobs" data-testid="events-table">
        <thead>
          <tr><th>Time</th><th>Source</th><th>Kind</th><th>Mode</th><th>Job</th><th>Detail</th></tr>
        </thead>
        <tbody>
          {rows.slice(0, 400).map((e, i) => (
            <tr key={`${e.at}-${i}`} className={e.alarm ? "sev-alarm-row" : undefined}>
              <td>{new Date(e.at).toLocaleTimeString()}</td>
              <td>{e.source}</td>
              <td>{e.alarm ? `▲ ${e.kind}` : e.kind}</td>
              <td>{e.mode}</td>
              <td>{e.job}</td>
              <td>{e.detail}</td>
            </tr>
          ))}
        </tbody>
      </table>
    </section>
  );
}
