import { useEffect, useMemo, useState } from "react";
import { errorsOf, makeApi, type Api } from "./api/client";
import { commandDenial, denial, type RobotVerb } from "./lib/permissions";
import { ago, modeSeverity, modeWords } from "./lib/words";
import { signIn, storedToken, forgetToken, type Session } from "./session";
import { useRobot, type RobotView } from "./useRobot";
import { ActionButton, Confirm, StateBadge } from "./components/common";
import { SignIn } from "./components/SignIn";
import { RobotPanel, modeOf } from "./components/RobotPanel";
import { JobForm } from "./components/JobForm";
import { Queue } from "./components/Queue";
import { History } from "./components/History";
import { Events } from "./components/Events";

const ROBOT_ID = "cogiro-1";
const TABS = ["Robot", "New job", "Queue", "History", "Events"] as const;
type Tab = (typeof TABS)[number];

export function App() {
  const [session, setSession] = useState<Session | null>(null);
  const [restoring, setRestoring] = useState(() => storedToken() !== null);
  useEffect(() => {
    const t = storedToken();
    if (!t) return;
    signIn(t)
      .then(setSession)
      .catch(() => forgetToken())
      .finally(() => setRestoring(false));
  }, []);
  if (restoring) return <p className="signin">Signing in…</p>;
  if (!session) return <SignIn onSession={setSession} />;
  return (
    <Console
      session={session}
      onSignOut={() => {
        forgetToken();
        setSession(null);
      }}
    />
  );
}

function Console({ session, onSignOut }: { session: Session; onSignOut: () => void }) {
  const api = useMemo(() => makeApi(session.token), [session.token]);
  const [robotId, setRobotId] = useState(ROBOT_ID);
  const [robots, setRobots] = useState<string[]>([ROBOT_ID]);
  useEffect(() => {
    void api.GET("/api/v1/robots").then((r) => {
      if (r.data && r.data.length) {
        setRobots(r.data.map((x) => x.robot_id));
        setRobotId((cur) => (r.data!.some((x) => x.robot_id === cur) ? cur : r.data![0]!.robot_id));
      }
    });
  }, [api]);
  const robot = useRobot(api, session.token, robotId);
  const [tab, setTab] = useState<Tab>("Robot");
  const log = (detail: string) => robot.log({ kind: "console", mode: modeOf(robot) ?? "", detail, job_id: null });

  const mode = modeOf(robot);
  const online = robot.alive === true && robot.stream.live;
  // a failed or interrupted job holds the queue until an operator acknowledges: shown on every screen
  const [held, setHeld] = useState<{ job: string; reason: string } | null>(null);
  useEffect(() => {
    let cancelled = false;
    const poll = async () => {
      const r = await api.GET("/api/v1/robots/{robot_id}/queue", { params: { path: { robot_id: robotId } } });
      if (!cancelled && r.data) setHeld(r.data.held_by ? { job: r.data.held_by, reason: r.data.held_reason ?? "" } : null);
    };
    void poll().catch(() => undefined);
    const id = setInterval(() => void poll().catch(() => undefined), 2000);
    return () => {
      cancelled = true;
      clearInterval(id);
    };
  }, [api, robotId, robot.eventCount]);

  return (
    <div className="app">
      <header className="topbar">
        <div className="brand">cspr console</div>
        <label className="robot-pick">
          Robot{" "}
          <select value={robotId} onChange={(e) => setRobotId(e.target.value)}>
            {robots.map((r) => <option key={r}>{r}</option>)}
          </select>
        </label>
        <span data-testid="header-mode">
          <StateBadge text={online ? modeWords(mode) : "OFFLINE"} severity={online ? modeSeverity(mode) : "alarm"} label="Robot" />
        </span>
        <span className="who" data-testid="role">
          {session.name ? `${session.name}, ` : ""}role <b>{session.grants.role}</b>
        </span>
        <a className="btn" href={session.viewerUrl} target="_blank" rel="noopener" data-testid="viewer-link">
          3D view
        </a>
        <button type="button" className="btn" onClick={onSignOut}>Sign out</button>
        <div className="estop-spacer" aria-hidden="true" />
      </header>
      <EStop api={api} robot={robot} robotId={robotId} why={denial(session.grants, "robot_stop")} log={log} />
      <Banners robot={robot} mode={mode} online={online} />
      {held && (
        <div className="banner sev-attention-banner" role="status" data-testid="held-banner">
          ◆ QUEUE HELD by job {held.job}
          {held.reason ? ` (${held.reason})` : ""}: nothing is dispatched until an operator acknowledges it (Queue screen).
        </div>
      )}
      <nav className="tabs" role="tablist" aria-label="Screens">
        {TABS.map((t) => (
          <button key={t} type="button" role="tab" aria-selected={tab === t} className={`tab${tab === t ? " active" : ""}`} onClick={() => setTab(t)}>
            {t}
          </button>
        ))}
      </nav>
      <main>
        {tab === "Robot" && (
          <RobotPanel robot={robot} controls={<Commands api={api} robot={robot} robotId={robotId} session={session} online={online} log={log} />} />
        )}
        {tab === "New job" && (
          <JobForm api={api} token={session.token} robotId={robotId} grants={session.grants} onSubmitted={log} />
        )}
        {tab === "Queue" && <Queue api={api} robotId={robotId} grants={session.grants} refreshKey={robot.eventCount} log={log} />}
        {tab === "History" && <History api={api} token={session.token} robotId={robotId} grants={session.grants} refreshKey={robot.eventCount} log={log} />}
        {tab === "Events" && <Events api={api} robotId={robotId} events={robot.events} />}
      </main>
    </div>
  );
}

/** Offline and e-stopped states stand out on every screen; the normal state shows nothing here. */
function Banners({ robot, mode, online }: { robot: RobotView; mode: string | null; online: boolean }) {
  const [, setNow] = useState(0);
  useEffect(() => {
    const id = setInterval(() => setNow((n) => n + 1), 1000);
    return () => clearInterval(id);
  }, []);
  if (!online && robot.alive !== null) {
    const seen = robot.lastSeen;
    return (
      <div className="banner sev-alarm" role="alert" data-testid="offline-banner">
        ▲ ROBOT OFFLINE —{" "}
        {seen ? `last seen ${new Date(seen).toLocaleTimeString()} (${ago(Date.now() - seen)})` : "not seen since the console opened"}
        {robot.stream.connected ? "" : "; reconnecting to the stream…"}
      </div>
    );
  }
  if (mode === "estopped") {
    return (
      <div className="banner sev-alarm" role="alert" data-testid="estop-banner">
        ▲ EMERGENCY STOPPED — the robot stays stopped until an operator resets it (Robot screen, Reset).
      </div>
    );
  }
  if (mode === "faulted") {
    return <div className="banner sev-alarm" role="alert">▲ FAULTED — see the faults on the Robot screen.</div>;
  }
  return null;
}

/**
 * The emergency stop: fixed at the top right of every screen, away from the other buttons, one click, sent at
 * once (no confirmation, never rate-limited by the service). Disabled only for a role that may not stop.
 */
function EStop({ api, robot, robotId, why, log }: { api: Api; robot: RobotView; robotId: string; why: string | null; log: (m: string) => void }) {
  const [last, setLast] = useState<string | null>(null);
  const press = async () => {
    setLast("sending…");
    try {
      const r = await api.POST("/api/v1/robots/{robot_id}/commands/{verb}", { params: { path: { robot_id: robotId, verb: "estop" } } });
      const msg = r.data
        ? r.data.accepted ? "e-stop accepted" : `e-stop refused: ${r.data.reason}`
        : `e-stop failed: ${errorsOf(r.response.status, r.error).map((e) => e.error_description).join("; ")}`;
      setLast(msg);
      log(msg);
    } catch (err) {
      setLast(`e-stop not sent: ${String(err)}`);
      log(`e-stop not sent: ${String(err)}`);
    }
    robot.refresh();
  };
  return (
    <div className="estop-box">
      <button type="button" className="estop" aria-label="Emergency stop" disabled={why !== null} title={why ?? undefined} onClick={() => void press()}>
        E-STOP
      </button>
      {why && <span className="why estop-why">{why}</span>}
      {last && <span className="estop-last" role="status">{last}</span>}
    </div>
  );
}

const VERB_LABEL: Record<Exclude<RobotVerb, "estop">, string> = {
  pause: "Pause",
  resume: "Resume",
  abort: "Abort",
  reset: "Reset",
  home: "Home",
};

function Commands(props: { api: Api; robot: RobotView; robotId: string; session: Session; online: boolean; log: (m: string) => void }) {
  const { api, robot, robotId, session, online } = props;
  const [confirm, setConfirm] = useState<RobotVerb | null>(null);
  const [reply, setReply] = useState<string | null>(null);
  const valid = (robot.state?.valid_commands as string[] | undefined) ?? null;
  const mode = modeOf(robot);
  const send = async (verb: RobotVerb) => {
    setReply(`${verb}: sending…`);
    const r = await api.POST("/api/v1/robots/{robot_id}/commands/{verb}", { params: { path: { robot_id: robotId, verb } } });
    const msg = r.data
      ? `${verb} ${r.data.accepted ? "accepted" : "refused"}${r.data.reason ? `: ${r.data.reason}` : ""} (mode ${r.data.mode})`
      : `${verb} failed: ${errorsOf(r.response.status, r.error).map((e) => e.error_description).join("; ")}`;
    setReply(msg);
    props.log(msg);
    robot.refresh();
  };
  return (
    <div>
      <div className="command-row">
        {(Object.keys(VERB_LABEL) as (keyof typeof VERB_LABEL)[]).map((v) => (
          <ActionButton key={v} id={`cmd-${v}`} label={VERB_LABEL[v]} why={commandDenial(session.grants, v, valid, mode, online)}
            onClick={() => (v === "reset" || v === "home" ? setConfirm(v) : void send(v))} />
        ))}
      </div>
      <p className="muted">Start is sent by the job service when it dispatches a job (Queue screen).</p>
      {reply && <p role="status" data-testid="command-reply">{reply}</p>}
      {confirm && (
        <Confirm
          title={confirm === "reset" ? "Reset the robot?" : "Home the robot?"}
          confirmLabel={confirm === "reset" ? "Confirm reset" : "Confirm home"}
          onCancel={() => setConfirm(null)}
          onConfirm={() => {
            const v = confirm;
            setConfirm(null);
            void send(v);
          }}
        >
          {confirm === "reset"
            ? "Check that the cell is clear and the cause of the stop is removed. The robot leaves the stopped state (it does not move by itself)."
            : "The robot moves to its home pose. Check that the cell is clear."}
        </Confirm>
      )}
    </div>
  );
}
