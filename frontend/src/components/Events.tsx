import type { RobotEvent } from "../useRobot";

/** The robot's events from the stream and the console's own actions, newest first. */
export function Events({ events }: { events: RobotEvent[] }) {
  return (
    <section className="panel" aria-label="Events">
      <h2>Events</h2>
      <table className="jobs" data-testid="events-table">
        <thead>
          <tr><th>Time</th><th>Source</th><th>Kind</th><th>Mode</th><th>Job</th><th>Detail</th></tr>
        </thead>
        <tbody>
          {events.map((e, i) => (
            <tr key={`${e.at}-${i}`} className={e.kind === "fault" || e.mode === "estopped" || e.mode === "faulted" ? "sev-alarm-row" : undefined}>
              <td>{new Date(e.at).toLocaleTimeString()}</td>
              <td>{e.source}</td>
              <td>{e.kind}</td>
              <td>{e.mode}</td>
              <td>{e.job_id ?? ""}</td>
              <td>{e.detail}</td>
            </tr>
          ))}
        </tbody>
      </table>
    </section>
  );
}
