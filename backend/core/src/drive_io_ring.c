/* Drive I/O through lock-free SPSC rings to external drives. See cspr/drive_io_ring.h. */
#include "cspr/drive_io_ring.h"

#include <math.h>
#include <string.h>

cspr_status cspr_drive_io_ring_init(cspr_drive_io_ring *d, int m, int max_stale_ticks)
{
    if (!d || m < 1 || m > CSPR_MAX_CABLES || max_stale_ticks < 0) return CSPR_INVALID_INPUT;
    memset(d, 0, sizeof *d);
    d->m = m;
    d->max_stale_ticks = max_stale_ticks;
    cspr_spsc_init(&d->meas_ring, d->meas_slots, CSPR_DRIVE_RING_CAP, sizeof(cspr_drive_sample));
    cspr_spsc_init(&d->cmd_ring, d->cmd_slots, CSPR_DRIVE_RING_CAP, sizeof(cspr_drive_command));
    atomic_store(&d->stale_ticks_shared, 0);
    atomic_store(&d->writes_shared, 0);
    return CSPR_OK;
}

cspr_status cspr_drive_io_ring_set_extrapolation(cspr_drive_io_ring *d, double dt, int max_ticks)
{
    if (!d || !(dt >= 0.0) || !isfinite(dt) || max_ticks < 0) return CSPR_INVALID_INPUT;
    d->extrapolate_dt = dt;
    d->extrapolate_max_ticks = max_ticks;
    return CSPR_OK;
}

static cspr_status ring_read(void *ctx, cspr_drive_measurement *out)
{
    cspr_drive_io_ring *d = ctx;
    ++d->rep.reads;
    /* latest-sample semantics: drain, keep the newest */
    while (cspr_spsc_pop(&d->meas_ring, &d->latest)) {
        d->have_sample = 1;
        d->fresh = 1;
        ++d->rep.samples;
    }
    const int m = d->m;
    memset(out, 0, sizeof *out);
    out->m = m;
    if (!d->have_sample) {
        out->stale = 1;
        out->faults = CSPR_DRIVE_FAULT_COMM | (d->stale_run > d->max_stale_ticks ? CSPR_DRIVE_FAULT_STALE : 0);
        return CSPR_INVALID_INPUT;
    }
    memcpy(out->q, d->latest.q, sizeof(double) * (size_t)m);
    double h = 0.0; /* [s] */
    if (d->extrapolate_dt > 0.0) {
        /* ticks since the sample: 0 on its tick (until the write), then stale_run + 1; bounded */
        int64_t k = d->fresh ? 0 : d->stale_run + 1;
        if (k > d->extrapolate_max_ticks) k = d->extrapolate_max_ticks;
        h = (double)k * d->extrapolate_dt;
        for (int i = 0; i < m; ++i) out->q[i] += d->latest.qd[i] * h;
    }
    if (d->latest.pose_valid) {
        out->pose_valid = 1;
        for (int j = 0; j < 6; ++j) {
            out->pose[j] = d->latest.pose[j] + d->latest.pose_rate[j] * h;
            out->pose_rate[j] = d->latest.pose_rate[j];
        }
    }
    memcpy(out->qd, d->latest.qd, sizeof(double) * (size_t)m);
    out->tension_valid = d->latest.tension_valid;
    if (out->tension_valid) memcpy(out->tension, d->latest.tension, sizeof(double) * (size_t)m);
    out->seq = d->latest.seq;
    out->stale = !d->fresh;
    /* a fresh sample ends a stale run */
    out->faults = d->latest.faults | (!d->fresh && d->stale_run > d->max_stale_ticks ? CSPR_DRIVE_FAULT_STALE : 0);
    return CSPR_OK;
}

static cspr_status ring_write(void *ctx, const cspr_drive_command *cmd)
{
    cspr_drive_io_ring *d = ctx;
    ++d->rep.writes;
    if (d->fresh) {
        d->stale_run = 0;
    } else {
        ++d->rep.stale_ticks;
        ++d->stale_run;
        if (d->stale_run > d->rep.max_stale_run) d->rep.max_stale_run = d->stale_run;
        atomic_store_explicit(&d->stale_ticks_shared, d->rep.stale_ticks, memory_order_relaxed);
    }
    d->fresh = 0;
    atomic_store_explicit(&d->writes_shared, d->rep.writes, memory_order_relaxed);
    for (int i = 0; i < d->m; ++i)
        if (!isfinite(cmd->torque[i])) return CSPR_INVALID_INPUT;
    if (!cspr_spsc_push(&d->cmd_ring, cmd)) ++d->rep.commands_dropped; /* the bridge is behind: it reads the newest */
    return CSPR_OK;
}

static void ring_report(void *ctx, cspr_drive_report *out)
{
    const cspr_drive_io_ring *d = ctx;
    *out = d->rep;
}

cspr_drive_io cspr_drive_io_ring_io(cspr_drive_io_ring *d)
{
    const cspr_drive_io io = {d, ring_read, ring_write, ring_report};
    return io;
}

int cspr_drive_ring_push_measurement(cspr_drive_io_ring *d, const cspr_drive_sample *s)
{
    return cspr_spsc_push(&d->meas_ring, s);
}

int cspr_drive_ring_pop_command(cspr_drive_io_ring *d, cspr_drive_command *out)
{
    int got = 0;
    while (cspr_spsc_pop(&d->cmd_ring, out)) got = 1;
    return got;
}

int64_t cspr_drive_ring_ticks(const cspr_drive_io_ring *d)
{
    return atomic_load_explicit(&((cspr_drive_io_ring *)d)->writes_shared, memory_order_relaxed);
}
