/* The daemon's 1 kHz tick in C, for the project's own network on a socket: receive
 * (recvmmsg), checks (length, E2E profile 2 CRC, DBC ranges, alive counter), the inputs'
 * freshness, D30's torque frames, the kernel's step (_kernel.c), the accelerometer aid
 * (aid.c), health and mode, the due estimate frames encoded and protected, sendmmsg. Python
 * keeps what is not per tick (daemon/ctick.py: the config, the bus and its reopening, the
 * pacing, the diag pages, the calibration from this tick's records, telemetry, systemd).
 *
 * Each function is the twin of a Python one (named in its comment), operation for operation:
 * the frames are the Python tick's bit for bit (tests/daemon/test_ctick.py). The DBC's
 * messages come as tables (tick_message) that ctick.py builds from the codec at start-up, so
 * a relocated or edited DBC works as it does in Python.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <math.h>
#include <stdint.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <time.h>

#include "../core/_kernel.c" /* the kernel and the aid: one translation unit */

enum { IN_WHEEL_SPEED, IN_BRAKE, IN_DRIVE, IN_ACCEL };
enum { OUT_FORCES, OUT_SPEED, OUT_STATUS, OUT_DIAG, OUT_GRIP, OUT_GRIP_FRONT, OUT_GRIP_REAR };
enum { REJ_CRC, REJ_COUNTER, REJ_LENGTH, REJ_RANGE, REJ_OTHER };
enum { MODE_STARTING, MODE_RUNNING, MODE_DEGRADED, MODE_STOPPING };
enum { CM_INITIAL, CM_OK, CM_OK_SOME_LOST, CM_REPEATED, CM_WRONG_SEQUENCE };
enum { FLAG_REMOTE = 1, FLAG_ERROR = 2, FLAG_FD = 4 };
enum { FORMAT_SOCKETCAN, FORMAT_RECORD }; /* struct can_frame; the bench's "<dIB8s" record */
enum { TX_NONE, TX_FD, TX_BUFFER }; /* the link is down (counted), a socket, a test's buffer */

#define MAX_INTERVAL 0.2 /* inputs.py */
#define INTERVAL_GAIN 0.125
#define STALE_INTERVALS 3.0

static uint8_t crc_table[256];

static void crc_init(void)
{ /* e2e._crc8h2f_table */
    for (int byte = 0; byte < 256; byte++) {
        int crc = byte;
        for (int k = 0; k < 8; k++) crc = crc & 0x80 ? ((crc << 1) ^ 0x2F) & 0xFF : (crc << 1) & 0xFF;
        crc_table[byte] = (uint8_t)crc;
    }
}

static uint8_t crc8(const uint8_t *d, int n, const int32_t *ids)
{ /* e2e.crc */
    uint8_t v = 0xFF;
    for (int k = 1; k < n; k++) v = crc_table[v ^ d[k]];
    return crc_table[v ^ (uint8_t)ids[d[1] & 0x0F]] ^ 0xFF;
}

static uint64_t field_mask(int bits) { return bits >= 64 ? ~0ULL : (1ULL << bits) - 1; }

static int64_t floor_div(int64_t a, int64_t b)
{ /* Python's a // b (b > 0) */
    int64_t q = a / b;
    return (a % b != 0 && a < 0) ? q - 1 : q;
}

/* ---- the codec (network.MessageCodec) ------------------------------------------------------ */

static int decode(const tick_message *m, const uint8_t *d, int len, double *out)
{ /* MessageCodec.decode: -1, or the reason the frame is rejected */
    if (len != m->length) return REJ_LENGTH;
    if (len < 2 || d[0] != crc8(d, len, m->data_ids)) return REJ_CRC;
    uint64_t word = 0;
    for (int k = len - 1; k >= 0; k--) word = (word << 8) | d[k];
    for (int i = 0; i < m->n_signals; i++) {
        const tick_signal *s = &m->signal[i];
        int64_t raw = (int64_t)((word >> s->shift) & field_mask(s->bits));
        if (s->is_signed && (raw >> (s->bits - 1)) & 1) raw -= (int64_t)1 << s->bits;
        double x = (double)raw * s->scale + s->offset;
        if (s->has_invalid && raw == s->invalid_raw) {
            x = NAN;
        } else if (!(s->lo - s->tol <= x && x <= s->hi + s->tol)) {
            return REJ_RANGE;
        }
        out[i] = x;
    }
    return -1;
}

static void encode(const tick_message *m, const double *x, int counter, uint8_t *out)
{ /* MessageCodec.encode: NaN the invalid value, the rest saturated at the DBC's range;
   * to_raw is cantools' round((x - offset) / scale); then e2e.protect */
    uint64_t word = (uint64_t)(counter & 0x0F) << 8;
    for (int i = 0; i < m->n_signals; i++) {
        const tick_signal *s = &m->signal[i];
        double v = x[i];
        v = isfinite(v) ? py_min(py_max(v, s->lo), s->hi)
                        : (double)s->invalid_raw * s->scale + s->offset;
        int64_t raw = (int64_t)rint((v - s->offset) / s->scale);
        word |= ((uint64_t)raw & field_mask(s->bits)) << s->shift;
    }
    for (int k = 0; k < m->length; k++) out[k] = (uint8_t)(word >> (8 * k));
    out[1] = (uint8_t)((out[1] & 0xF0) | (counter & 0x0F));
    out[0] = crc8(out, m->length, m->data_ids);
}

/* the codec alone, for the tests' random frames and values (test_ctick.py) */
int tick_decode(const tick_message *m, const uint8_t *data, int len, double *out)
{
    crc_init();
    return decode(m, data, len, out);
}

void tick_encode(const tick_message *m, const double *x, int counter, uint8_t *out)
{
    crc_init();
    encode(m, x, counter, out);
}

/* ---- the receiver (inputs.Inputs, e2e.CounterMonitor, inputs.RateMeter) -------------------- */

static int counter_accept(tick_input *in, int counter, double t, int status)
{ /* CounterMonitor._accept */
    double gap = t - in->cm_last_time;
    if (in->cm_last >= 0 && status != CM_OK_SOME_LOST && 0.0 <= gap && gap < 1.0) {
        double rate = in->cm_interval == 0.0 ? 1.0 : gap > in->cm_interval ? 0.2 : 0.02;
        in->cm_interval += rate * (gap - in->cm_interval);
    }
    in->cm_last = counter;
    in->cm_last_time = t;
    in->cm_candidate = -1;
    in->cm_candidate_run = 0;
    return status;
}

static int counter_check(tick_input *in, int counter, double t)
{ /* CounterMonitor.check: 4 bits, max_delta 3, sync_frames 2, first_gap 0.1 s */
    const int mask = 0x0F, max_delta = 3, sync_frames = 2;
    counter &= mask;
    double limit = in->cm_interval != 0.0 ? py_max(in->cm_timeout, 10.0 * in->cm_interval) : 0.1;
    if (in->cm_last < 0 || t - in->cm_last_time > limit)
        return counter_accept(in, counter, t, CM_INITIAL);
    int delta = (counter - in->cm_last) & mask;
    if (delta == 0) return CM_REPEATED;
    if (delta <= max_delta) {
        in->cm_lost += delta - 1;
        return counter_accept(in, counter, t, delta == 1 ? CM_OK : CM_OK_SOME_LOST);
    }
    if (in->cm_candidate >= 0 && ((counter - in->cm_candidate) & mask) == 1)
        in->cm_candidate_run++;
    else
        in->cm_candidate_run = 1;
    in->cm_candidate = counter;
    if (in->cm_candidate_run > sync_frames) return counter_accept(in, counter, t, CM_INITIAL);
    return CM_WRONG_SEQUENCE;
}

static void rate_arrived(tick_input *in, double t)
{ /* RateMeter.arrived */
    double gap = t - in->rate_last, *r = in->rate_recent;
    in->rate_last = t;
    if (!(0.0 < gap && gap <= MAX_INTERVAL)) return;
    r[0] = r[1]; r[1] = r[2]; r[2] = gap;
    if (r[0] == 0.0) return;
    double med = py_max(py_min(r[0], r[1]), py_min(py_max(r[0], r[1]), r[2]));
    in->rate_interval = in->rate_interval == 0.0 ? med
                                                 : in->rate_interval + INTERVAL_GAIN * (med - in->rate_interval);
}

static int fresh(const tick_state *s, int i, double t)
{ /* Inputs.fresh */
    return t - s->input[i].received_at <= s->input[i].budget;
}

static void receive(const tick_params *p, tick_state *s, const tick_frame *f, double t)
{ /* Inputs.receive of the project's own inputs (OwnInput) */
    int i = 0;
    while (i < TICK_INPUTS && !(p->input[i].length && p->input[i].frame_id == f->frame_id)) i++;
    if (i == TICK_INPUTS || (f->flags & (FLAG_REMOTE | FLAG_ERROR | FLAG_FD))) {
        s->rejected[REJ_OTHER]++;
        return;
    }
    double v[TICK_SIGNALS];
    int why = decode(&p->input[i], f->data, f->length, v);
    if (why >= 0) {
        s->rejected[why]++;
        return;
    }
    tick_input *in = &s->input[i];
    double stamp = f->stamp, gap_t = isnan(stamp) || !p->gaps_on_stamps ? t : stamp;
    int status = counter_check(in, f->data[1] & 0x0F, gap_t);
    if (status == CM_REPEATED || status == CM_WRONG_SEQUENCE) {
        s->rejected[REJ_COUNTER]++;
        return;
    }
    if (i == IN_ACCEL) {
        s->acceleration = v[0];
    } else {
        double *target = i == IN_WHEEL_SPEED ? s->wheel_speed
                         : i == IN_BRAKE ? s->brake_pressure : s->drive_torque;
        for (int w = 0; w < FXP_WHEELS; w++) target[w] = v[w];
        if (i == IN_BRAKE) s->new_brake = 1;
        if (i == IN_DRIVE) s->new_drive = 1;
    }
    in->received_at = t;
    in->accepted++;
    rate_arrived(in, gap_t);
    in->budget = py_max(in->dbc_budget, STALE_INTERVALS * in->rate_interval);
    if (i == IN_WHEEL_SPEED) {
        if (s->new_wheel_speed) s->superseded++;
        s->new_wheel_speed = 1;
        s->wheel_speed_time = t;
        s->wheel_speed_stamp = stamp;
    }
}

/* ---- the tick (EstimatorService.tick) ------------------------------------------------------- */

static int started(const tick_params *p, const tick_state *s)
{ /* Inputs.started */
    for (int i = 0; i < TICK_INPUTS; i++)
        if (p->input[i].length && !s->input[i].optional && s->input[i].accepted == 0) return 0;
    return 1;
}

static void step(const tick_params *p, tick_state *s, double now, double dt)
{
    const double nan4[FXP_WHEELS] = {NAN, NAN, NAN, NAN};
    s->got_wheel_speed = s->new_wheel_speed;
    const double *speeds = s->new_wheel_speed ? s->wheel_speed : nan4;
    s->new_wheel_speed = 0;
    int ok = fresh(s, IN_BRAKE, now) && fresh(s, IN_DRIVE, now); /* Inputs.torque_known */
    for (int w = 0; w < FXP_WHEELS; w++)
        ok = ok && isfinite(s->brake_pressure[w]) && isfinite(s->drive_torque[w]);
    s->torque_ok = ok;
    double frames[2 * FXP_WHEELS]; /* EstimatorService._unseen */
    for (int w = 0; w < FXP_WHEELS; w++) {
        double b = s->brake_pressure[w];
        frames[w] = s->new_brake && b == b ? p->brake_gain * (b > 0.0 ? b : 0.0) : NAN;
        frames[FXP_WHEELS + w] = s->new_drive ? s->drive_torque[w] : NAN;
    }
    s->new_brake = s->new_drive = 0;
    host_torque_frames_step(&s->torque_frames, dt, frames);
    host_vehicle_step(&p->kernel, &s->kernel, dt, speeds, s->brake_pressure, s->drive_torque,
                      s->torque_frames.unseen, &s->est);
    host_vehicle_out *est = &s->est;
    if (p->has_aid) {
        double a = p->input[IN_ACCEL].length && fresh(s, IN_ACCEL, now) ? s->acceleration : NAN;
        double torque[FXP_WHEELS], drive = 0.0, brake = 0.0, wheels = 0.0;
        for (int w = 0; w < FXP_WHEELS; w++) { /* vehicle.wheel_torque, NaN pressure none */
            double b = s->brake_pressure[w];
            torque[w] = s->drive_torque[w] - p->brake_gain * py_max(b == b ? b : 0.0, 0.0);
        }
        host_aid_step(&p->aid, &s->aid, dt, a, est, s->wheel_speed, torque);
        for (int w = 0; w < FXP_WHEELS; w++) { /* OnlineCalibration.step's inputs */
            drive += s->drive_torque[w];
            brake += s->brake_pressure[w] > 0.0 ? s->brake_pressure[w] : 0.0;
            wheels += s->wheel_speed[w];
        }
        int usable = est->v_valid != 0.0;
        for (int w = 0; w < FXP_WHEELS; w++)
            if ((int)est->wheel[w].health & p->unusable) usable = 0;
        if (s->n_calibration < TICK_CALIBRATION) {
            tick_calibration *c = &s->calibration[s->n_calibration++];
            c->dt = dt; c->a = a; c->v = est->v; c->usable = usable; c->wheel_speed = wheels;
            c->drive = drive; c->brake = p->brake_gain * brake; c->torque_known = ok;
        }
    }
    int all_valid = 1;
    for (int w = 0; w < FXP_WHEELS; w++) { /* EstimatorService._health */
        int h = (int)est->wheel[w].health;
        if (!(ok && isfinite(s->brake_pressure[w]) && isfinite(s->drive_torque[w])))
            h = (h & ~FXP_VALID) | FXP_STALE;
        s->health[w] = h;
        all_valid = all_valid && (h & FXP_VALID);
    }
    if (p->has_grip) { /* the road's grip on what is sent (EstimatorService.tick) */
        double a = p->has_aid && p->input[IN_ACCEL].length && fresh(s, IN_ACCEL, now)
                   ? s->acceleration : NAN;
        double force[FXP_WHEELS], health[FXP_WHEELS];
        for (int w = 0; w < FXP_WHEELS; w++) {
            force[w] = est->wheel[w].force;
            health[w] = (double)s->health[w];
        }
        host_friction_step(&p->grip, &s->grip, dt, force, speeds, health, est->v, a);
    }
    if (!started(p, s))
        s->mode = MODE_STARTING;
    else if (s->mode != MODE_STOPPING)
        s->mode = all_valid ? MODE_RUNNING : MODE_DEGRADED;
    s->speed_valid = est->v_valid != 0.0 && fresh(s, IN_WHEEL_SPEED, now);
}

static void values(const tick_params *p, const tick_state *s, int k, int64_t misses, double *x)
{ /* payloads.tire_forces, vehicle_speed, status, road_grip, grip_axle */
    const host_vehicle_out *e = &s->est;
    int64_t rejected = 0;
    switch (k) {
    case OUT_FORCES:
        for (int w = 0; w < FXP_WHEELS; w++)
            x[w] = s->health[w] & FXP_VALID ? e->wheel[w].force : NAN;
        break;
    case OUT_SPEED:
        x[0] = s->speed_valid ? e->v : NAN;
        for (int w = 0; w < FXP_WHEELS; w++)
            x[1 + w] = s->health[w] & FXP_VALID ? e->wheel[w].slip : NAN;
        break;
    case OUT_STATUS:
        for (int r = 0; r < TICK_REJECTS; r++) rejected += s->rejected[r];
        for (int w = 0; w < FXP_WHEELS; w++) x[w] = (double)s->health[w];
        x[4] = s->speed_valid;
        x[5] = s->mode;
        x[6] = (double)(misses % 256);
        x[7] = (double)(rejected % 256);
        break;
    case OUT_GRIP: /* payloads.road_grip */
        for (int w = 0; w < FXP_WHEELS; w++)
            x[w] = s->health[w] & FXP_VALID ? s->grip.mu_used[w] : NAN;
        x[4] = (double)friction_car_surface(&p->grip, &s->grip);
        break;
    case OUT_GRIP_FRONT: /* payloads.grip_axle */
    case OUT_GRIP_REAR:
        for (int j = 0; j < 2; j++) {
            int w = (k == OUT_GRIP_FRONT ? 0 : 2) + j;
            x[4 * j] = s->grip.mu_max[w];
            x[4 * j + 1] = s->grip.mu_lo[w];
            x[4 * j + 2] = s->grip.mu_hi[w];
            x[4 * j + 3] = (double)s->grip.state[w];
        }
        break;
    }
}

/* ---- frames in and out ---------------------------------------------------------------------- */

static double wall_clock(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    return (double)ts.tv_sec + ts.tv_nsec * 1e-9;
}

static double monotonic(void)
{ /* time.monotonic */
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + ts.tv_nsec * 1e-9;
}

static int from_wire(int format, const uint8_t *b, ssize_t n, const struct msghdr *h,
                     tick_frame *f)
{ /* a received datagram as a frame; 0 if it is none (too short) */
    memset(f, 0, sizeof *f);
    f->stamp = NAN;
    if (format == FORMAT_RECORD) { /* buses.UnixSocketBus.FRAME: <dIB8s */
        if (n < 21) return 0;
        uint32_t id;
        memcpy(&f->stamp, b, 8);
        memcpy(&id, b + 8, 4);
        f->frame_id = (int32_t)id;
        f->length = b[12] > 8 ? 8 : b[12];
        memcpy(f->data, b + 13, (size_t)f->length);
    } else { /* struct can_frame or canfd_frame; the driver's stamp in a control message */
        if (n < 16) return 0;
        uint32_t id;
        memcpy(&id, b, 4);
        f->frame_id = (int32_t)(id & 0x1FFFFFFFu);
        f->flags = (id & 0x40000000u ? FLAG_REMOTE : 0) | (id & 0x20000000u ? FLAG_ERROR : 0)
                   | (n > 16 ? FLAG_FD : 0);
        f->length = b[4] > 8 ? 8 : b[4];
        memcpy(f->data, b + 8, (size_t)f->length);
        for (struct cmsghdr *c = CMSG_FIRSTHDR(h); c; c = CMSG_NXTHDR((struct msghdr *)h, c)) {
            if (c->cmsg_level != SOL_SOCKET) continue;
            if (c->cmsg_type == SCM_TIMESTAMPNS) {
                struct timespec ts;
                memcpy(&ts, CMSG_DATA(c), sizeof ts);
                f->stamp = (double)ts.tv_sec + ts.tv_nsec * 1e-9;
            } else if (c->cmsg_type == SCM_TIMESTAMP) {
                struct timeval tv;
                memcpy(&tv, CMSG_DATA(c), sizeof tv);
                f->stamp = (double)tv.tv_sec + tv.tv_usec * 1e-6;
            }
        }
    }
    if (f->stamp == 0.0) f->stamp = NAN; /* (python-can: a zero stamp is none) */
    return 1;
}

static int to_wire(int format, uint32_t id, const uint8_t *data, int len, uint8_t *b)
{
    if (format == FORMAT_RECORD) {
        double now = wall_clock();
        memcpy(b, &now, 8);
        memcpy(b + 8, &id, 4);
        b[12] = (uint8_t)len;
        memset(b + 13, 0, 8);
        memcpy(b + 13, data, (size_t)len);
        return 21;
    }
    memset(b, 0, 16);
    memcpy(b, &id, 4);
    b[4] = (uint8_t)len;
    memcpy(b + 8, data, (size_t)len);
    return 16;
}

void tick_init(const tick_params *p, tick_state *s)
{
    crc_init();
    host_init(&p->kernel, &s->kernel);
    host_aid_init(&p->aid, &s->aid);
    host_friction_init(&p->grip, &s->grip);
    for (int i = 0; i < TICK_INPUTS; i++) {
        tick_input *in = &s->input[i];
        in->received_at = -INFINITY;
        in->budget = in->dbc_budget; /* (ctick.py sets dbc_budget, cm_timeout, optional) */
        in->rate_last = -INFINITY;
        in->rate_recent[0] = in->rate_recent[1] = in->rate_recent[2] = 0.0;
        in->rate_interval = in->cm_last_time = in->cm_interval = 0.0;
        in->cm_lost = in->accepted = 0;
        in->cm_last = in->cm_candidate = -1;
        in->cm_candidate_run = 0;
    }
    for (int w = 0; w < FXP_WHEELS; w++)
        s->wheel_speed[w] = s->brake_pressure[w] = s->drive_torque[w] = NAN;
    host_torque_frames_init(&s->torque_frames);
    s->acceleration = NAN;
    s->wheel_speed_time = -INFINITY;
    s->wheel_speed_stamp = s->latency = NAN;
    s->last_slot = -1;
    s->mode = MODE_STARTING;
}

/* One tick at ``now`` (monotonic s), ``dt`` since the last, on grid slot ``slot`` (ticks and
 * deadlines missed; ``misses`` the latter): the frames queued on rx_fd (or, rx_fd < 0, the
 * n_in frames of ``in``), the step, the due frames on tx_fd (tx: TX_FD), into ``out`` (up to
 * TICK_OUTPUTS frames, TX_BUFFER) or counted as errors (TX_NONE). Returns the frames read, or
 * -errno of a failed read; *closed is set when the sender went away (a record socket's EOF). */
int64_t tick_run(const tick_params *p, tick_state *s, double now, double dt, int64_t slot,
                 int64_t misses, int rx_fd, const tick_frame *in, int64_t n_in, int tx,
                 int tx_fd, tick_frame *out, int64_t *n_out, int *closed)
{
    uint8_t rx_buf[TICK_BATCH][80], rx_ctl[TICK_BATCH][64]; /* (on the stack: reentrant) */
    struct mmsghdr msgs[TICK_BATCH];
    struct iovec iov[TICK_BATCH];
    int64_t got = 0, err = 0;
    *closed = 0;
    *n_out = 0;
    if (rx_fd >= 0) {
        for (int k = 0; k < TICK_BATCH; k++) {
            iov[k].iov_base = rx_buf[k];
            iov[k].iov_len = sizeof rx_buf[k];
            memset(&msgs[k].msg_hdr, 0, sizeof msgs[k].msg_hdr);
            msgs[k].msg_hdr.msg_iov = &iov[k];
            msgs[k].msg_hdr.msg_iovlen = 1;
            msgs[k].msg_hdr.msg_control = rx_ctl[k];
            msgs[k].msg_hdr.msg_controllen = sizeof rx_ctl[k];
        }
        int n = recvmmsg(rx_fd, msgs, TICK_BATCH, MSG_DONTWAIT, NULL);
        if (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK) err = -errno;
        for (int k = 0; k < n; k++) {
            tick_frame f;
            if (msgs[k].msg_len == 0 && p->frame_format == FORMAT_RECORD) {
                *closed = 1; /* (the sender's end of a sequenced-packet socket closed) */
                break;
            }
            if (from_wire(p->frame_format, rx_buf[k], msgs[k].msg_len, &msgs[k].msg_hdr, &f)) {
                receive(p, s, &f, now);
                got++;
            }
        }
    } else {
        for (int64_t k = 0; k < n_in && k < TICK_BATCH; k++, got++) receive(p, s, &in[k], now);
    }
    s->frames_read += got;
    step(p, s, now, dt);
    /* the due messages: a cycle's slot on the grid passed since the last tick */
    int64_t last = s->last_slot;
    s->last_slot = slot;
    uint8_t tx_buf[TICK_OUTPUTS][24];
    struct mmsghdr txm[TICK_OUTPUTS];
    struct iovec txv[TICK_OUTPUTS];
    int due[TICK_OUTPUTS], n_due = 0, forces_due = 0;
    s->diag_due = 0;
    for (int k = 0; k < TICK_OUTPUTS; k++) {
        int64_t every = p->every[k], phase = p->phase[k];
        if (!p->output[k].length
            || floor_div(slot - phase, every) == floor_div(last - phase, every))
            continue;
        if (k == OUT_DIAG) { /* Python's: its pages */
            s->diag_due = 1;
            continue;
        }
        forces_due |= k == OUT_FORCES;
        double x[TICK_SIGNALS];
        tick_frame f;
        values(p, s, k, misses, x);
        memset(&f, 0, sizeof f);
        f.frame_id = p->output[k].frame_id;
        f.length = p->output[k].length;
        encode(&p->output[k], x, s->counter[k], f.data);
        s->counter[k] = (s->counter[k] + 1) & 0x0F;
        if (!p->transmit) {
            s->withheld++;
            continue;
        }
        if (tx == TX_NONE) {
            s->tx_errors++;
            continue;
        }
        if (tx == TX_BUFFER) {
            out[*n_out] = f;
            (*n_out)++;
            s->sent[k]++;
            continue;
        }
        int len = to_wire(p->frame_format, (uint32_t)f.frame_id, f.data, f.length, tx_buf[n_due]);
        txv[n_due].iov_base = tx_buf[n_due];
        txv[n_due].iov_len = (size_t)len;
        memset(&txm[n_due].msg_hdr, 0, sizeof txm[n_due].msg_hdr);
        txm[n_due].msg_hdr.msg_iov = &txv[n_due];
        txm[n_due].msg_hdr.msg_iovlen = 1;
        due[n_due++] = k;
    }
    if (n_due) {
        int sent = sendmmsg(tx_fd, txm, (unsigned)n_due, MSG_DONTWAIT);
        sent = sent < 0 ? 0 : sent;
        for (int j = 0; j < sent; j++) s->sent[due[j]]++;
        s->tx_errors += n_due - sent;
    }
    s->latency = NAN; /* EstimatorService._add_latency: at the forces' send */
    if (s->got_wheel_speed && forces_due) {
        double age = wall_clock() - s->wheel_speed_stamp; /* telemetry.since */
        s->latency = isfinite(age) && 0.0 <= age && age < 1.0
            ? age : monotonic() - s->wheel_speed_time; /* (no stamp: from the socket read) */
    }
    return err ? err : got;
}

/* ---- the loop (runtime.timing.Pacer, daemon.phase.PhaseLock) -------------------------------- */

#define PHASE_GAIN 0.1
#define PHASE_STEP 50e-6
#define PHASE_QUANTILE 0.99
#define PHASE_QUANTILE_STEP 5e-6
#define PHASE_MEAN_GAIN 0.05
#define PHASE_LOCK_FRAMES 100

static double phase_update(tick_clock *c, double wait)
{ /* PhaseLock.update: the grid's shift after a frame waited ``wait`` s for its tick */
    double period = c->period;
    if (!(0.0 <= wait && wait < period)) return 0.0;
    double err = wait - c->target;
    err -= period * rint(err / period);
    double dev = wait - c->mean;
    dev -= period * rint(dev / period);
    c->mean += PHASE_MEAN_GAIN * dev;
    c->frames++;
    if (c->frames > PHASE_LOCK_FRAMES) {
        if (-dev > c->jitter)
            c->jitter += PHASE_QUANTILE_STEP * PHASE_QUANTILE;
        else
            c->jitter = py_max(c->jitter - PHASE_QUANTILE_STEP * (1.0 - PHASE_QUANTILE), 0.0);
        c->target = py_min(c->margin + c->jitter, 0.8 * c->period);
    }
    return -py_min(py_max(PHASE_GAIN * err, -PHASE_STEP), PHASE_STEP);
}

static void sleep_until(double t)
{
    struct timespec ts;
    ts.tv_sec = (time_t)t;
    ts.tv_nsec = (long)((t - (double)ts.tv_sec) * 1e9);
    if (ts.tv_nsec >= 1000000000L) { ts.tv_sec++; ts.tv_nsec -= 1000000000L; }
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR) {}
}

/* Up to max_ticks (<= TICK_RING) ticks on the deadline grid, each as tick_run on the sockets;
 * returns after a tick whose diag page is due, a failed read (its -errno), the sender's end
 * (*closed) or max_ticks: the ticks run. The lateness and latency measured go to the ring
 * (Python adds them to its histograms). */
int64_t tick_loop(const tick_params *p, tick_state *s, tick_clock *c, int64_t max_ticks,
                  int rx_fd, int tx, int tx_fd, int *closed)
{
    int64_t k = 0, n_out = 0;
    c->n_lateness = c->n_latency = 0;
    *closed = 0;
    if (max_ticks > TICK_RING) max_ticks = TICK_RING;
    while (k < max_ticks) {
        double deadline = c->deadline, now = monotonic(); /* Pacer.wait */
        if (deadline - now > c->spin) sleep_until(deadline - c->spin);
        while ((now = monotonic()) < deadline) {}
        double late = now - deadline;
        c->lateness[c->n_lateness++] = late;
        int64_t skipped = (int64_t)(late / c->period);
        c->missed += skipped;
        c->ticks++;
        double grid = deadline + (double)skipped * c->period, dt = grid - c->last_tick;
        c->last_tick = grid;
        c->deadline = grid + c->period;
        double wall = wall_clock(); /* the tick's start on the frames' timestamp clock */
        int64_t got = tick_run(p, s, now, dt, c->ticks + c->missed, c->missed, rx_fd, NULL, 0,
                               tx, tx_fd, NULL, &n_out, closed);
        k++;
        if (s->latency == s->latency) c->latency[c->n_latency++] = s->latency;
        if (s->got_wheel_speed && c->phase_lock) { /* EstimatorService._lock_phase */
            double age = wall - s->wheel_speed_stamp;
            if (isfinite(age) && 0.0 <= age && age < 1.0) {
                double shift = phase_update(c, age);
                c->deadline += shift;
                c->shifted += shift;
            }
        }
        if (got < 0) return got; /* -errno: the caller reopens the bus */
        if (*closed || s->diag_due) break;
    }
    return k;
}
