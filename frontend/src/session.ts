// Sign-in: the token is checked with GET /api/v1/session, which gives the role and, per permission, whether the
// role has it. The token is kept in sessionStorage: it survives a reload of this tab, not the closing of the tab.
import { makeApi } from "./api/client";
import { grantsForRole, type Grants } from "./lib/permissions";

const KEY = "cspr.console.token";

export interface Session {
  token: string;
  name: string;
  grants: Grants;
  viewerUrl: string; // the live 3D view (cspr viz) this console links to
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
  const r = await makeApi(token).GET("/api/v1/session");
  if (!r.data) {
    throw new Error(
      r.response.status === 401 ? "The token is not valid (unknown or revoked)" : `Sign-in failed (HTTP ${r.response.status})`,
    );
  }
  const allowed = r.data.permissions.filter((p) => p.allowed).map((p) => p.permission);
  try {
    sessionStorage.setItem(KEY, token);
  } catch {
    /* not kept */
  }
  return { token, name: r.data.name, grants: grantsForRole(r.data.role, allowed), viewerUrl: r.data.viewer_url };
}
