import { useEffect, useMemo, useState, type FormEvent } from "react";
import { errorsOf, rawJson, type Api, type Schemas, type Workspace } from "../api/client";
import { placeErrors, type PlacedErrors } from "../lib/errors";
import { defaultJob, newClientRef, toBody, type JobForm as Form, type PoseForm } from "../lib/job";
import { denial, type Grants } from "../lib/permissions";
import { SEGMENTS, SEGMENT_WORDS } from "../lib/words";
import { ActionButton, FieldErrors } from "./common";
import { Preview } from "./Preview";
import { WorkspaceMap } from "./WorkspaceMap";

/** The dry run's answer (POST /api/v1/jobs/validate). */
export type PreviewResult = Schemas["JobProfile"];

const POSE_AXES: { k: keyof PoseForm; label: string }[] = [
  { k: "x", label: "x [m]" },
  { k: "y", label: "y [m]" },
  { k: "z", label: "z [m]" },
  { k: "rx", label: "rx [°]" },
  { k: "ry", label: "ry [°]" },
  { k: "rz", label: "rz [°]" },
];

const EMPTY: PlacedErrors = { fields: {}, segments: {}, general: [] };

export function JobForm(props: { api: Api; token: string; robotId: string; grants: Grants; onSubmitted: (msg: string) => void }) {
  const { api, token, robotId, grants } = props;
  const [f, setF] = useState<Form>(() => defaultJob(robotId));
  const [errs, setErrs] = useState<PlacedErrors>(EMPTY);
  const [result, setResult] = useState<string | null>(null);
  const [busy, setBusy] = useState(false);
  const [preview, setPreview] = useState<PreviewResult | null>(null);
  const [previewNote, setPreviewNote] = useState<string | null>(null);
  const [clickSets, setClickSets] = useState<"pick" | "place">("pick");
  const [ws, setWs] = useState<Workspace | null>(null);
  const [wsNote, setWsNote] = useState<string | null>(null);
  const noJobs = denial(grants, "jobs");

  // the feasible region for the chosen payload at the pick height (debounced: one request per pause in typing)
  const z = clickSets === "pick" ? f.pick.z : f.place.z;
  useEffect(() => {
    if (!Number.isFinite(z) || !Number.isFinite(f.payload_kg)) return;
    const id = setTimeout(async () => {
      const r = await api.GET("/api/v1/robots/{robot_id}/workspace", {
        params: { path: { robot_id: robotId }, query: { z, payload_kg: f.payload_kg, nx: 41, ny: 31 } },
      });
      if (r.data) {
        setWs(r.data);
        setWsNote(null);
      } else {
        setWsNote(errorsOf(r.response.status, r.error).map((e) => e.error_description).join("; "));
      }
    }, 300);
    return () => clearTimeout(id);
  }, [api, robotId, z, f.payload_kg]);

  const setNum = (path: string, raw: string) => {
    const v = raw.trim() === "" ? Number.NaN : Number(raw);
    setF((old) => {
      const n = structuredClone(old) as unknown as Record<string, unknown>;
      const [a, b] = path.split(".");
      if (b) (n[a!] as Record<string, number>)[b] = v;
      else n[a!] = v;
      return n as unknown as Form;
    });
    setPreview(null);
  };

  const submit = async () => {
    setBusy(true);
    setResult(null);
    try {
      const r = await rawJson(token, "POST", "/api/v1/jobs", toBody(f));
      if (r.status === 201 || r.status === 200) {
        const j = r.json as { id: string; client_ref: string };
        setErrs(EMPTY);
        const msg = `Job ${j.id} (${j.client_ref}) ${r.status === 201 ? "queued" : "was already submitted"}`;
        setResult(msg);
        props.onSubmitted(msg);
        setF((old) => ({ ...old, client_ref: newClientRef() }));
      } else {
        setErrs(placeErrors(errorsOf(r.status, r.json)));
      }
    } catch (err) {
      setErrs({ ...EMPTY, general: [`The job service did not answer: ${String(err)}`] });
    } finally {
      setBusy(false);
    }
  };

  const runPreview = async () => {
    setPreviewNote("Computing the margins along the path…");
    try {
      const r = await rawJson(token, "POST", "/api/v1/jobs/validate", toBody(f));
      if (r.status === 200) {
        const p = r.json as PreviewResult;
        setPreview(p);
        setErrs(placeErrors(p.errors ?? []));
        setPreviewNote(null);
      } else if (r.status === 404 || r.status === 405) {
        setPreview(null);
        setPreviewNote("This job service has no preview (POST /api/v1/jobs/validate).");
      } else {
        setPreview(null);
        setErrs(placeErrors(errorsOf(r.status, r.json)));
        setPreviewNote("The preview was refused: see the fields marked.");
      }
    } catch (err) {
      setPreviewNote(`The job service did not answer: ${String(err)}`);
    }
  };

  const num = (path: string, label: string, value: number, step = "any") => {
    const id = `f-${path.replace(".", "-")}`;
    const msgs = errs.fields[path];
    return (
      <div className={`field${msgs ? " has-error" : ""}`} key={path}>
        <label htmlFor={id}>{label}</label>
        <input
          id={id}
          type="number"
          step={step}
          value={Number.isFinite(value) ? value : ""}
          onChange={(e) => setNum(path, e.target.value)}
          aria-invalid={msgs ? true : undefined}
          aria-describedby={msgs ? `${id}-err` : undefined}
        />
        <FieldErrors msgs={msgs} id={`${id}-err`} />
      </div>
    );
  };

  const poseFields = (which: "pick" | "place") => (
    <fieldset className="pose-fields">
      <legend>{which === "pick" ? "Pick pose" : "Place pose"}</legend>
      {POSE_AXES.map(({ k, label }) => num(`${which}.${k}`, `${which === "pick" ? "Pick" : "Place"} ${label}`, f[which][k]))}
    </fieldset>
  );

  const segErrors = useMemo(() => SEGMENTS.filter((s) => errs.segments[s]), [errs]);

  return (
    <section className="job-grid" aria-label="New job">
      <form className="panel job-form" noValidate onSubmit={(e: FormEvent) => { e.preventDefault(); if (!noJobs) void submit(); }}>
        <h2>New pick-and-place job</h2>
        <div className="field">
          <label htmlFor="f-client_ref">Client reference</label>
          <input id="f-client_ref" value={f.client_ref} onChange={(e) => setF({ ...f, client_ref: e.target.value })}
            aria-describedby={errs.fields["client_ref"] ? "f-client_ref-err" : undefined} />
          <FieldErrors msgs={errs.fields["client_ref"]} id="f-client_ref-err" />
        </div>
        {poseFields("pick")}
        {poseFields("place")}
        <fieldset className="pose-fields">
          <legend>Motion</legend>
          {num("payload_kg", "Payload [kg]", f.payload_kg)}
          {num("speed_m_s", "Speed [m/s]", f.speed_m_s)}
          {num("approach_height_m", "Approach height [m]", f.approach_height_m)}
          {num("lift_height_m", "Lift height [m]", f.lift_height_m)}
          {num("retreat_height_m", "Retreat height [m]", f.retreat_height_m)}
          {num("dwell_s", "Dwell [s]", f.dwell_s)}
          {num("priority", "Priority (−100 to 100)", f.priority, "1")}
        </fieldset>
        <div className="path-errors" aria-live="polite">
          {segErrors.map((s) => (
            <div key={s} className="field-error" role="alert" data-testid={`segment-error-${s}`}>
              <b>{SEGMENT_WORDS[s]}:</b> {errs.segments[s]!.join(" ")}
            </div>
          ))}
          {errs.general.map((g, i) => (
            <div key={i} className="field-error" role="alert">{g}</div>
          ))}
        </div>
        <div className="form-buttons">
          <button type="button" className="btn" onClick={runPreview}>Preview margins</button>
          <ActionButton id="submit-job" label={busy ? "Submitting…" : "Submit job"} kind="primary" why={noJobs} busy={busy}
            onClick={() => void submit()} />
        </div>
        {result && <p className="ok-note" role="status" data-testid="submit-result">{result}</p>}
      </form>
      <div className="panel">
        <h2>Workspace (top view)</h2>
        <div role="radiogroup" aria-label="A click on the map sets" className="click-sets">
          <span>A click sets:</span>
          {(["pick", "place"] as const).map((w) => (
            <label key={w}>
              <input type="radio" name="click-sets" checked={clickSets === w} onChange={() => setClickSets(w)} /> {w}
            </label>
          ))}
        </div>
        <WorkspaceMap ws={ws} pick={f.pick} place={f.place}
          onClick={(x, y) => {
            setF((old) => ({ ...old, [clickSets]: { ...old[clickSets], x: Math.round(x * 100) / 100, y: Math.round(y * 100) / 100 } }));
            setPreview(null);
          }} />
        {wsNote && <p className="field-error">{wsNote}</p>}
        <h2>Preview: tension margin along the path</h2>
        {previewNote && <p role="status">{previewNote}</p>}
        {preview && <Preview p={preview} />}
      </div>
    </section>
  );
}
