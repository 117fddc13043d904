import { useEffect, useRef, type ReactNode } from "react";
import type { Severity } from "../lib/words";

/** A state in words, with its severity as a class (colour and a symbol: never colour alone). */
export function StateBadge({ text, severity, label }: { text: string; severity: Severity; label?: string }) {
  const mark = severity === "alarm" ? "\u25B2 " : severity === "attention" ? "\u25C6 " : "";
  return (
    <span className={`badge sev-${severity}`} aria-label={label ? `${label}: ${text}` : undefined}>
      {mark}
      {text}
    </span>
  );
}

/** A button that, when disabled, says why next to it (not only in a tooltip): the role or the mode. */
export function ActionButton(props: {
  label: string;
  onClick: () => void;
  why: string | null;
  busy?: boolean;
  kind?: "normal" | "primary" | "danger";
  id?: string;
}) {
  const { label, onClick, why, busy, kind = "normal", id } = props;
  const whyId = id ? `${id}-why` : undefined;
  return (
    <span className="action">
      <button
        type="button"
        id={id}
        className={`btn btn-${kind}`}
        disabled={why !== null || busy}
        aria-describedby={why && whyId ? whyId : undefined}
        title={why ?? undefined}
        onClick={onClick}
      >
        {label}
      </button>
      {why !== null && (
        <span className="why" id={whyId}>
          {why}
        </span>
      )}
    </span>
  );
}

export function FieldErrors({ msgs, id }: { msgs: string[] | undefined; id: string }) {
  if (!msgs || msgs.length === 0) return null;
  return (
    <div className="field-error" id={id} role="alert">
      {msgs.map((m, i) => (
        <div key={i}>{m}</div>
      ))}
    </div>
  );
}

/** A modal confirmation (reset asks before it is sent). Focus goes to Cancel; Escape cancels. */
export function Confirm(props: { title: string; children: ReactNode; confirmLabel: string; onConfirm: () => void; onCancel: () => void }) {
  const cancelRef = useRef<HTMLButtonElement>(null);
  useEffect(() => {
    cancelRef.current?.focus();
    const onKey = (e: KeyboardEvent) => {
      if (e.key === "Escape") props.onCancel();
    };
    window.addEventListener("keydown", onKey);
    return () => window.removeEventListener("keydown", onKey);
  }, [props]);
  return (
    <div className="modal-backdrop">
      <div className="modal" role="dialog" aria-modal="true" aria-labelledby="confirm-title">
        <h2 id="confirm-title">{props.title}</h2>
        <div>{props.children}</div>
        <div className="modal-buttons">
          <button type="button" className="btn" ref={cancelRef} onClick={props.onCancel}>
            Cancel
          </button>
          <button type="button" className="btn btn-primary" onClick={props.onConfirm}>
            {props.confirmLabel}
          </button>
        </div>
      </div>
    </div>
  );
}

export function fmt(v: number | null | undefined, digits = 1): string {
  if (v === null || v === undefined || !Number.isFinite(v)) return "—";
  const s = v.toFixed(digits);
  return /^-0(\.0*)?$/.test(s) ? s.slice(1) : s; // no "-0.000" for a value that rounds to zero
}
