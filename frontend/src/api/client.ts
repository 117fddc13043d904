// Calls to the job service: openapi-fetch over the types generated from its OpenAPI document (schema.d.ts, made
// by `npm run gen-api`; tests/test_console_api_types.py fails when it drifts from the service). Same origin: the
// console is served by the job service itself (the Vite dev server proxies /api in development).
import createClient, { type Middleware } from "openapi-fetch";
import type { components, paths } from "./schema";

export type Schemas = components["schemas"];
export type JobPublic = Schemas["JobPublic"];
export type ErrorItem = Schemas["ErrorItem"];
export type ErrorResponse = Schemas["ErrorResponse"];
export type QueueState = Schemas["QueueStatePublic"];
export type RobotPublic = Schemas["RobotPublic"];
export type Workspace = Schemas["WorkspacePublic"];
export type CommandReply = Schemas["CommandReply"];

export const API_BASE = "";

export type Api = ReturnType<typeof createClient<paths>>;

export function makeApi(token: string): Api {
  const api = createClient<paths>({ baseUrl: API_BASE });
  const auth: Middleware = {
    onRequest({ request }) {
      request.headers.set("Authorization", `Bearer ${token}`);
      return request;
    },
  };
  api.use(auth);
  return api;
}

/** A route the service may not have yet (added by later releases): plain fetch, typed here, 404 = not there. */
export async function rawJson(
  token: string,
  method: string,
  path: string,
  body?: unknown,
): Promise<{ status: number; json: unknown }> {
  const r = await fetch(`${API_BASE}${path}`, {
    method,
    headers: { Authorization: `Bearer ${token}`, ...(body !== undefined ? { "Content-Type": "application/json" } : {}) },
    body: body !== undefined ? JSON.stringify(body) : undefined,
  });
  let json: unknown = null;
  try {
    json = await r.json();
  } catch {
    json = null;
  }
  return { status: r.status, json };
}

/** The errors of a 4xx/5xx body, or one made from the status when the body is not the service's error model. */
export function errorsOf(status: number, body: unknown): ErrorItem[] {
  const b = body as Partial<ErrorResponse> | null;
  if (b && Array.isArray(b.errors) && b.errors.length > 0) return b.errors;
  const msg = b && typeof b.message === "string" ? b.message : `the service answered HTTP ${status}`;
  return [{ error_type: "http_error", error_level: "FATAL", error_description: msg, error_references: [], hint: "" }];
}
