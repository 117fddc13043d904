// What a role may do. The console disables what the signed-in role may not do and says which role it needs, before
// any click. Whether the role has a permission comes from GET /api/v1/session (the service's PERMISSIONS table,
// backend/cspr/jobs/security.py); this copy of the table gives the lowest role needed for the reason's words and
// the grants when no list is given (unit tests).

export type Role = "viewer" | "integrator" | "operator";
export type Permission = "read" | "jobs" | "queue" | "requeue" | "robot_stop" | "robot_restart";

export const ROLES: readonly Role[] = ["viewer", "integrator", "operator"];

export const PERMISSION_ROLES: Record<Permission, readonly Role[]> = {
  read: ["viewer", "integrator", "operator"],
  jobs: ["integrator", "operator"],
  queue: ["integrator", "operator"],
  requeue: ["operator"],
  robot_stop: ["integrator", "operator"],
  robot_restart: ["operator"],
};

export const ROBOT_VERBS = ["pause", "resume", "abort", "reset", "home", "estop"] as const;
export type RobotVerb = (typeof ROBOT_VERBS)[number];

export const VERB_PERMISSION: Record<RobotVerb, Permission> = {
  pause: "robot_stop",
  abort: "robot_stop",
  estop: "robot_stop",
  resume: "robot_restart",
  reset: "robot_restart",
  home: "robot_restart",
};

export interface Grants {
  role: string;
  permissions: ReadonlySet<string>;
}

export function grantsForRole(role: string, fromService?: readonly string[]): Grants {
  if (fromService) return { role, permissions: new Set(fromService) };
  const perms = new Set<string>();
  for (const [p, roles] of Object.entries(PERMISSION_ROLES)) {
    if ((roles as readonly string[]).includes(role)) perms.add(p);
  }
  return { role, permissions: perms };
}

/** Why an action is not allowed, or null when it is: "needs the integrator role (signed in as viewer)". */
export function denial(g: Grants, p: Permission): string | null {
  if (g.permissions.has(p)) return null;
  const lowest = PERMISSION_ROLES[p][0] ?? "operator";
  return `needs the ${lowest} role (signed in as ${g.role})`;
}

/**
 * Why a robot command button is disabled, or null when it may be pressed: the role first, then the robot's mode
 * (its valid_commands), then the connection.
 */
export function commandDenial(
  g: Grants,
  verb: RobotVerb,
  validCommands: readonly string[] | null,
  mode: string | null,
  online: boolean,
): string | null {
  const byRole = denial(g, VERB_PERMISSION[verb]);
  if (byRole) return byRole;
  if (!online) return "robot offline";
  if (validCommands && !validCommands.includes(verb)) return `not possible while ${mode ?? "in this mode"}`;
  return null;
}
