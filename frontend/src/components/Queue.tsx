import { useEffect, useState } from "react";
import { errorsOf, type Api, type JobPublic, type QueueState } from "../api/client";
import { denial, type Grants } from "../lib/permissions";
import { JOB_STATE_WORDS, jobStateSeverity } from "../lib/words";
import { ActionButton, StateBadge } from "./common";

/** The robot's queue: its switches, the active job and the queued ones in dispatch order, with their actions. */
export function Queue(props: { api: Api; robotId: string; grants: Grants; refreshKey: number; log: (m: string) => void }) {
  const { api, robotId, grants } = props;
  const [q, setQ] = useState<QueueState | null>(null);
  const [jobs, setJobs] = useState<Record<string, JobPublic>>({});
  const [err, setErr] = useState<string | null>(null);
  const [tick, setTick] = useState(0);
  const noJobs = denial(grants, "jobs");
  const noQueue = denial(grants, "queue");

  useEffect(() => {
    let cancelled = false;
    const load = async () => {
      const r = await api.GET("/api/v1/robots/{robot_id}/queue", { params: { path: { robot_id: robotId } } });
      const l = await api.GET("/api/v1/jobs", { params: { query: { robot_id: robotId, limit: 200 } } });
      if (cancelled) return;
      if (r.data) setQ(r.data);
      if (l.data) setJobs(Object.fromEntries(l.data.items.map((j) => [j.id, j])));
    };
    void load().catch(() => undefined);
    const id = setInterval(() => void load().catch(() => undefined), 1000);
    return () => {
      cancelled = true;
      clearInterval(id);
    };
  }, [api, robotId, tick, props.refreshKey]);

  const act = async (what: string, call: () => Promise<{ error?: unknown; response: Response }>) => {
    setErr(null);
    const r = await call();
    if (!r.response.ok) {
      const m = errorsOf(r.response.status, r.error).map((e) => e.error_description).join("; ");
      setErr(`${what}: ${m}`);
      props.log(`${what} refused: ${m}`);
    } else {
      props.log(what);
    }
    setTick((t) => t + 1);
  };
  const path = (id: string) => ({ params: { path: { job_id: id } } });
  const setSwitch = (body: { paused?: boolean; auto_advance?: boolean }, what: string) =>
    act(what, () => api.PATCH("/api/v1/robots/{robot_id}/queue", { params: { path: { robot_id: robotId } }, body }));

  const active = q?.active ? jobs[q.active] : undefined;
  return (
    <section className="panel" aria-label="Queue">
      <h2>Queue of {robotId}</h2>
      {q && (
        <div className="queue-switches">
          <StateBadge text={q.paused ? "Dispatching PAUSED" : "Dispatching"} severity={q.paused ? "attention" : "normal"} />
          <ActionButton id="q-pause" label={q.paused ? "Resume dispatching" : "Pause dispatching"} why={noQueue}
            onClick={() => void setSwitch({ paused: !q.paused }, q.paused ? "queue resumed" : "queue paused")} />
          <label className="switch">
            <input type="checkbox" checked={q.auto_advance} disabled={noQueue !== null}
              onChange={(e) => void setSwitch({ auto_advance: e.target.checked }, `auto-advance ${e.target.checked ? "on" : "off"}`)} />
            Auto-advance {noQueue && <span className="why">{noQueue}</span>}
          </label>
          <ActionButton id="q-advance" label="Advance one job" why={noQueue ?? (q.auto_advance ? "auto-advance is on" : null)}
            onClick={() => void act("queue advanced", () => api.POST("/api/v1/robots/{robot_id}/queue/advance", { params: { path: { robot_id: robotId } } }))} />
        </div>
      )}
      {err && <p className="field-error" role="alert">{err}</p>}
      <h3>Active</h3>
      {active ? <JobRow j={active} /> : <p>None</p>}
      {active && (
        <ActionButton id="cancel-active" label="Cancel the active job" why={noJobs} kind="danger"
          onClick={() => void act(`cancel ${active.id}`, () => api.POST("/api/v1/jobs/{job_id}/cancel", path(active.id)))} />
      )}
      <h3>Queued ({q?.queued.length ?? 0}), in dispatch order</h3>
      <table className="jobs" data-testid="queue-table">
        <thead>
          <tr><th>Job</th><th>State</th><th>Priority</th><th>Payload</th><th>Actions</th></tr>
        </thead>
        <tbody>
          {(q?.queued ?? []).map((id, k) => {
            const j = jobs[id];
            return (
              <tr key={id}>
                <td>{id}<br /><small>{j?.client_ref}</small></td>
                <td><StateBadge text={JOB_STATE_WORDS[j?.state ?? "queued"] ?? "Queued"} severity="normal" /></td>
                <td><Priority j={j} disabled={noJobs} onSet={(p) => void act(`priority of ${id} to ${p}`, () => api.PATCH("/api/v1/jobs/{job_id}", { ...path(id), body: { priority: p } }))} /></td>
                <td>{j ? `${j.payload_kg} kg` : ""}</td>
                <td className="row-actions">
                  <ActionButton label="Move to front" why={noJobs ?? (k === 0 ? "already first" : null)}
                    onClick={() => void act(`move ${id} to front`, () => api.POST("/api/v1/jobs/{job_id}/move-to-front", path(id)))} />
                  <ActionButton label="Cancel" why={noJobs}
                    onClick={() => void act(`cancel ${id}`, () => api.POST("/api/v1/jobs/{job_id}/cancel", path(id)))} />
                  <ActionButton label="Remove" why={noJobs}
                    onClick={() => void act(`remove ${id}`, () => api.DELETE("/api/v1/jobs/{job_id}", path(id)))} />
                </td>
              </tr>
            );
          })}
        </tbody>
      </table>
    </section>
  );
}

function Priority({ j, disabled, onSet }: { j: JobPublic | undefined; disabled: string | null; onSet: (p: number) => void }) {
  const [v, setV] = useState<string>(String(j?.priority ?? 0));
  useEffect(() => setV(String(j?.priority ?? 0)), [j?.priority]);
  return (
    <span className="priority">
      <input type="number" min={-100} max={100} step={1} value={v} aria-label={`priority of ${j?.id ?? "job"}`}
        disabled={disabled !== null} onChange={(e) => setV(e.target.value)} />
      <button type="button" className="btn" disabled={disabled !== null} title={disabled ?? undefined} onClick={() => onSet(Number(v))}>Set</button>
    </span>
  );
}

export function JobRow({ j }: { j: JobPublic }) {
  return (
    <div className="job-row" data-testid={`job-${j.id}`}>
      <b>{j.id}</b> ({j.client_ref}) <StateBadge text={JOB_STATE_WORDS[j.state] ?? j.state} severity={jobStateSeverity(j.state)} />{" "}
      motion {Math.min(j.leg + 1, j.legs_total)} of {j.legs_total}; {j.reason}
    </div>
  );
}
