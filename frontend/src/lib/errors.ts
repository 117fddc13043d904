// The job service's VDA 5050-style errors, placed where they belong in the form: an item whose references name a
// `field` (e.g. "pick.z") goes to that input, one that names a `segment` goes to that segment of the path, and
// anything else to the form's general message.

export interface ErrorRef {
  reference_key: string;
  reference_value: string;
}

export interface ErrorLike {
  error_type: string;
  error_description: string;
  error_references?: ErrorRef[];
  hint?: string;
}

export interface PlacedErrors {
  /** by form field, dotted as in the API: "pick.z", "payload_kg", "client_ref" */
  fields: Record<string, string[]>;
  /** by path segment name: "lift", "transfer" */
  segments: Record<string, string[]>;
  /** not about one field or segment */
  general: string[];
}

export function ref(e: ErrorLike, key: string): string | undefined {
  return e.error_references?.find((r) => r.reference_key === key)?.reference_value;
}

/** The text an operator reads: the description, then the hint if any. */
export function errorText(e: ErrorLike): string {
  if (!e.hint) return e.error_description;
  const hint = e.hint.charAt(0).toUpperCase() + e.hint.slice(1);
  return `${e.error_description.replace(/\.$/, "")}. ${hint}`;
}

/** pydantic's location may start with "body" (and says nothing about a field then): drop that prefix. */
export function normaliseField(field: string): string {
  return field.replace(/^body\.?/, "");
}

export function placeErrors(errors: ErrorLike[]): PlacedErrors {
  const out: PlacedErrors = { fields: {}, segments: {}, general: [] };
  for (const e of errors) {
    const field = ref(e, "field");
    const segment = ref(e, "segment");
    const text = errorText(e);
    if (field !== undefined && normaliseField(field) !== "") {
      (out.fields[normaliseField(field)] ??= []).push(text);
    } else if (segment !== undefined) {
      (out.segments[segment] ??= []).push(text);
    } else {
      out.general.push(text);
    }
  }
  return out;
}
