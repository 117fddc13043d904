import { Fragment, useEffect, useState } from "react";
import { API_BASE, errorsOf, type Api, type JobPublic } from "../api/client";
import { denial, type Grants } from "../lib/permissions";
import { JOB_STATE_WORDS, jobStateSeverity } from "../lib/words";
import { ActionButton, StateBadge } from "./common";

const STATES = ["", "queued", "dispatched", "running", "succeeded", "failed", "cancelled", "interrupted"] as const;

/** Every job, newest first, with filters, the CSV export and requeue of failed or interrupted jobs. */
export function History(props: { api: Api; token: string; robotId: string; grants: Grants; refreshKey: number; log: (m: string) => void }) {
  const { api, token, grants } = props;
  const [state, setState] = useState<string>("");
  const [robot, setRobot] = useState<string>(props.robotId);
  const [page, setPage] = useState<{ items: JobPublic[]; total: number } | null>(null);
  const [offset, setOffset] = useState(0);
  const [err, setErr] = useState<string | null>(null);
  const [tick, setTick] = useState(0);
  const [open, setOpen] = useState<string | null>(null);
  const noRequeue = denial(grants, "requeue");
  const LIMIT = 25;

  useEffect(() => {
    let cancelled = false;
    const load = async () => {
      const query: { limit: number; offset: number; state?: JobPublic["state"]; robot_id?: string } = { limit: LIMIT, offset };
      if (state) query.state = state as JobPublic["state"];
      if (robot) query.robot_id = robot;
      const r = await api.GET("/api/v1/jobs", { params: { query } });
      if (!cancelled && r.data) setPage({ items: r.data.items, total: r.data.total });
    };
    void load().catch(() => undefined);
    const id = setInterval(() => void load().catch(() => undefined), 2000);
    return () => {
      cancelled = true;
      clearInterval(id);
    };
  }, [api, state, robot, offset, tick, props.refreshKey]);

  const exportCsv = async () => {
    const qs = new URLSearchParams();
    if (state) qs.set("state", state);
    if (robot) qs.set("robot_id", robot);
    const r = await fetch(`${API_BASE}/api/v1/jobs/export.csv?${qs}`, { headers: { Authorization: `Bearer ${token}` } });
    if (!r.ok) {
      setErr(`export: HTTP ${r.status}`);
      return;
    }
    const url = URL.createObjectURL(await r.blob());
    const a = document.createElement("a");
    a.href = url;
    a.download = "cspr-jobs.csv";
    a.click();
    setTimeout(() => URL.revokeObjectURL(url), 1000);
  };

  const requeue = async (id: string) => {
    const r = await api.POST("/api/v1/jobs/{job_id}/requeue", { params: { path: { job_id: id } } });
    if (!r.response.ok) setErr(`requeue ${id}: ${errorsOf(r.response.status, r.error).map((e) => e.error_description).join("; ")}`);
    else props.log(`requeued ${id}`);
    setTick((t) => t + 1);
  };

  return (
    <section className="panel" aria-label="History">
      <h2>Job history</h2>
      <div className="filters">
        <label>State{" "}
          <select value={state} onChange={(e) => { setState(e.target.value); setOffset(0); }}>
            {STATES.map((s) => <option key={s} value={s}>{s ? JOB_STATE_WORDS[s] : "all"}</option>)}
          </select>
        </label>
        <label>Robot{" "}
          <input value={robot} onChange={(e) => { setRobot(e.target.value.trim()); setOffset(0); }} placeholder="all" size={12} />
        </label>
        <button type="button" className="btn" onClick={() => void exportCsv()}>Export CSV</button>
        <span>{page ? `${page.total} jobs` : ""}</span>
      </div>
      {err && <p className="field-error" role="alert">{err}</p>}
      <table className="jobs" data-testid="history-table">
        <thead>
          <tr><th>Job</th><th>State</th><th>Reason</th><th>Created</th><th>Finished</th><th></th></tr>
        </thead>
        <tbody>
          {(page?.items ?? []).map((j) => (
            <Fragment key={j.id}>
              <tr data-testid={`history-${j.client_ref}`}>
                <td>
                  <button type="button" className="link" aria-expanded={open === j.id} onClick={() => setOpen(open === j.id ? null : j.id)}>{j.id}</button>
                  <br /><small>{j.client_ref}</small>
                </td>
                <td><StateBadge text={JOB_STATE_WORDS[j.state] ?? j.state} severity={jobStateSeverity(j.state)} /></td>
                <td>{j.reason}</td>
                <td>{new Date(j.created_at).toLocaleString()}</td>
                <td>{j.finished_at ? new Date(j.finished_at).toLocaleString() : ""}</td>
                <td>
                  {(j.state === "failed" || j.state === "interrupted") && (
                    <ActionButton label="Requeue" why={noRequeue} onClick={() => void requeue(j.id)} />
                  )}
                </td>
              </tr>
              {open === j.id && (
                <tr>
                  <td colSpan={6}>
                    <ol className="transitions">
                      {j.transitions.map((t, i) => (
                        <li key={i}>{new Date(t.at).toLocaleTimeString()}: {t.from_state ?? "—"} → {t.to_state} ({t.reason})</li>
                      ))}
                    </ol>
                  </td>
                </tr>
              )}
            </Fragment>
          ))}
        </tbody>
      </table>
      <div className="pager">
        <button type="button" className="btn" disabled={offset === 0} onClick={() => setOffset(Math.max(0, offset - LIMIT))}>Newer</button>
        <button type="button" className="btn" disabled={!page || offset + LIMIT >= page.total} onClick={() => setOffset(offset + LIMIT)}>Older</button>
      </div>
    </section>
  );
}
