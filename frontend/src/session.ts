// Sign-in: the token is checked with GET /api/v1/session (role and permissions) or, on a service without it,
// GET /api/v1/whoami (role only; the permissions then come from the console's copy of the table). The token is
// kept in sessionStorage: it survives a reload of this tab, not the closing of the browser.
import { rawJson } from "./api/client";
import { grantsForRole, type Grants } from "./lib/permissions";

const KEY = "cspr.console.token";

export interface Session {
  token: string;
  name: string;
  grants: Grants;
}

export function storedToken(): string | null {
  try {
    return sessionStorage.getItem(KEY);
  } catch {
    return null;
  }
}

export function forgetToken(): void {
  try {
    sessionStorage.removeItem(KEY);
  } catch {
    /* storage disabled: nothing kept */
  }
}

export async function signIn(token: string): Promise<Session> {
  const s = await rawJson(token, "GET", "/api/v1/session");
  let role: string;
  let name = "";
  let permissions: string[] | undefined;
  if (s.status === 200) {
    const b = s.json as { role: string; name?: string; permissions?: unknown };
    role = b.role;
    name = b.name ?? "";
    if (Array.isArray(b.permissions)) {
      // either ["read", ...] or [{name: "read", ...}, ...]
      permissions = b.permissions.map((p) => (typeof p === "string" ? p : String((p as { name?: string }).name)));
    }
  } else if (s.status === 404) {
    const w = await rawJson(token, "GET", "/api/v1/whoami");
    if (w.status !== 200) throw new Error(w.status === 401 ? "The token is not valid (unknown or revoked)" : `Sign-in failed (HTTP ${w.status})`);
    const b = w.json as { role: string; name: string };
    role = b.role;
    name = b.name;
  } else if (s.status === 401) {
    throw new Error("The token is not valid (unknown or revoked)");
  } else {
    throw new Error(`Sign-in failed (HTTP ${s.status})`);
  }
  try {
    sessionStorage.setItem(KEY, token);
  } catch {
    /* not kept */
  }
  return { token, name, grants: grantsForRole(role, permissions) };
}
