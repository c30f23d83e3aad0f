/* Compiled sliding-mode observer: observer.py and observer_fixed.py line by line, in C.
 *
 * The Python classes are the reference; this file is their twin for the 1 kHz tick and the
 * offline replay (loaded with ctypes by kernel.py; no Python API, no allocation, no globals).
 * Float: the same IEEE double operations in the same order (compiled without FMA contraction),
 * so the results are bit for bit those of SlidingModeObserver. Fixed: the integer step of
 * fxp.c, the MCU firmware's own source, behind the floats of FixedPointObserver.step.
 * Every comment on the physics is in the Python files; this one only says where C differs.
 */
#include <math.h>
#include <stdint.h>

#include "fxp.c" /* one translation unit: the compiler inlines across the two */

#define MAX_SPEED 150.0
#define STEP_SLACK 0.1 /* observer.STEP_SLACK */
#define DESIGNS FXP_DESIGNS
#define WINDOW_CAP FXP_WINDOW_CAP

enum { VALID = 1, STALE = 2, LOCKED = 4, STANDSTILL = 8, RESET = 16, SATURATED = 32,
       UNCONVERGED = 64, DEAD_RECKONED = 128 };
/* the states that clear VALID: the force is not observable, or not known to be right */
enum { NOT_VALID = STALE | LOCKED | STANDSTILL | RESET | SATURATED | UNCONVERGED };

/* ---- float observer ---------------------------------------------------------------------- */

typedef struct { /* ObserverParams fields used in the loop, then Gains */
    double radius, low_speed, free_roll_force, deep_slip, lock_speed;
    double standstill_speed, max_step, max_gap, divergence_time, reset_hold;
    double theta1_init, theta2_init, theta2_min, theta2_max, consistency_window;
    double inv_j, fw, r, kappa, lambda1, e3_gain;
    double l2[3 * DESIGNS], l3[2 * DESIGNS], layer[DESIGNS], stale[DESIGNS];
    double q1, q2, f_max, a_max, inv_m, cx_over_m, inv_hold, inv_r, j_over_r, f_tol;
    double valid_v, valid_rw, jump_w, jump_f, jump_t, jump_v, jump_a, free_t, jump_k, f_slew;
} smo_params;

typedef struct {
    double w, v, f, f_held, th1, th2, s, torque, since_meas, saturated_for, reset_for, v_init;
    double y_last, y_win, win_t, sf, sf2, sd, sd2, unconverged_for, f_sample;
    double prev[6]; /* the window that closed last: y_win, win_t, sf, sf2, sd, sd2 */
    int32_t iv1, iv2, ema8;
    int32_t initialised, locked, deep, has_last, has_win, converged, design, has_prev;
    int32_t too_slow, anchored;
} smo_state;

/* Outputs are all doubles (health too), so Python reads a tick's result in one tolist(). */
typedef struct { double omega, v, force, slip, theta1, theta2, health; } wheel_out;

static double clipf(double x, double lo, double hi) { return x < lo ? lo : x > hi ? hi : x; }

static void smo_open_window(smo_state *o, int32_t has, double y, int keep)
{ /* SlidingModeObserver._open_window */
    o->has_prev = keep;
    if (keep) {
        o->prev[0] = o->y_win; o->prev[1] = o->win_t; o->prev[2] = o->sf;
        o->prev[3] = o->sf2; o->prev[4] = o->sd; o->prev[5] = o->sd2;
    }
    o->has_win = has;
    o->y_win = y;
    o->win_t = o->sf = o->sf2 = o->sd = o->sd2 = 0.0;
}
static double maxf(double a, double b) { return b > a ? b : a; } /* Python's max(a, b) */
static double minf(double a, double b) { return b < a ? b : a; }

static void smo_reset(const smo_params *p, smo_state *o, double omega, double v, double force)
{ /* reset(omega, v, force); omega NaN is None (waiting), v NaN is None */
    o->initialised = isfinite(omega);
    o->v_init = v;
    if (!o->initialised) omega = 0.0;
    o->w = clipf(omega, 0.0, MAX_SPEED / p->radius);
    v = isfinite(v) ? v : p->radius * o->w;
    o->v = clipf(v, 0.0, MAX_SPEED);
    o->f = clipf(isfinite(force) ? force : 0.0, -p->f_max, p->f_max);
    o->f_held = o->f_sample = o->f;
    o->th1 = p->theta1_init;
    o->th2 = p->theta2_init;
    o->s = o->torque = o->since_meas = o->saturated_for = o->reset_for = 0.0;
    o->locked = o->deep = 0;
    o->y_last = 0.0;
    o->has_last = o->converged = 0;
    o->unconverged_for = 0.0;
    o->anchored = 1;
    smo_open_window(o, 0, 0.0, 0);
    if (!o->initialised) { o->iv1 = o->iv2 = o->ema8 = 0; o->design = 0; o->too_slow = 0; }
}

void smo_init(const smo_params *p, smo_state *o) { smo_reset(p, o, NAN, NAN, 0.0); }

static void smo_judge(const smo_params *p, smo_state *o, double dy, double t, double sf,
                      double sf2, double sd, double sd2)
{
    double allowed = p->f_tol * t;
    double mean_err = sf - (sd - p->j_over_r * dy);
    double swing_f = sf2 * t - sf * sf;
    double swing_d = sd2 * t - sd * sd;
    if (fabs(mean_err) <= allowed && swing_f <= 2.0 * (allowed * allowed + swing_d))
        o->converged = 1;
    else
        o->unconverged_for = p->reset_hold;
}

static int smo_unconverged(const smo_params *p, const smo_state *o)
{ /* SlidingModeObserver.unconverged */
    return !o->converged || o->unconverged_for > 0.5 * p->max_step || o->too_slow;
}

static int smo_jumped(const smo_params *p, const smo_state *o, double y, double T,
                      double interval)
{ /* SlidingModeObserver._jumped */
    double dy = y - o->y_last;
    return dy > p->jump_w + interval * (p->jump_f + maxf(T, 0.0) * p->jump_t)
           || -dy > p->jump_w + interval * (p->jump_f + maxf(-T, 0.0) * p->jump_t)
           || (T < p->free_t && p->jump_k * (p->r * y) > o->v + p->jump_v + interval * p->jump_a);
}

static void smo_check_window(const smo_params *p, smo_state *o, double y)
{
    if (!o->has_win || o->win_t > (WINDOW_CAP + 0.5) * p->max_step) {
        smo_open_window(o, 1, y, 0);
        return;
    }
    if (o->win_t >= p->consistency_window - 0.5 * p->max_step) {
        smo_judge(p, o, y - o->y_win, o->win_t, o->sf, o->sf2, o->sd, o->sd2);
        smo_open_window(o, 1, y, 1);
    } else if (o->has_prev) {
        const double *q = o->prev;
        smo_judge(p, o, y - q[0], q[1] + o->win_t, q[2] + o->sf, q[3] + o->sf2, q[4] + o->sd,
                  q[5] + o->sd2);
    }
}

static void smo_substep(const smo_params *p, smo_state *o, double h, double y)
{ /* y NaN: no measurement at this sub-step */
    int has_y = !isnan(y);
    double T = o->torque, s;
    int32_t d = o->design;
    int held = !has_y && o->since_meas + h <= p->layer[d];
    double interval = o->since_meas + h;
    o->since_meas = has_y ? 0.0 : interval;
    o->unconverged_for = maxf(o->unconverged_for - h, 0.0);
    if (o->has_win) {
        double tr = (T - p->fw * o->w) * p->inv_r;
        o->win_t += h;
        o->sf += h * o->f;
        o->sf2 += h * o->f * o->f;
        o->sd += h * tr;
        o->sd2 += h * tr * tr;
    }
    if (has_y) {
        if (o->has_last) {
            if (smo_jumped(p, o, y, T, interval)) { /* _jump: start over, free rolling */
                smo_reset(p, o, y, NAN, 0.0);
                o->reset_for = p->reset_hold;
                return;
            }
            fxp_learn_interval((int64_t)rint(interval / p->max_step), &o->iv1, &o->iv2,
                               &o->ema8, &o->design, &o->too_slow);
        }
        o->y_last = y;
        o->has_last = 1;
    }
    double v = o->v, yl = o->y_last;
    d = o->design;
    int was_locked = o->locked;
    int slow = o->has_last && p->radius * yl < p->lock_speed;
    o->locked = slow && v > p->standstill_speed;
    if (o->locked && !was_locked && smo_unconverged(p, o)) o->anchored = 0;
    if (slow && !o->locked) {
        o->anchored = 1;
        o->w = yl; o->v = p->radius * yl; o->f = 0.0; o->s = 0.0; o->locked = 0;
        o->converged = 0;
        smo_open_window(o, 0, 0.0, 0);
        return;
    }
    if (has_y) {
        smo_check_window(p, o, y);
        if (fabs(o->f - o->f_sample) > p->f_slew) /* one interval behind (D19) */
            o->unconverged_for = maxf(o->unconverged_for, interval);
        o->f_sample = o->f;
    }
    double w_pred = clipf(o->w + h * p->inv_j * (T - p->fw * o->w - p->r * o->f),
                          0.0, MAX_SPEED / p->radius);
    if (o->locked) {
        s = 0.0;
        o->w = has_y ? y : w_pred;
    } else if (!has_y) {
        s = held ? o->s : 0.0;
        o->w = maxf(w_pred + h * p->lambda1 * s, 0.0);
    } else {
        s = clipf((y - w_pred) / (p->lambda1 * (p->layer[d] + h)), -1.0, 1.0);
        o->w = maxf(w_pred + h * p->lambda1 * s, 0.0);
    }
    o->s = s;
    if (has_y && fabs(s) >= 1.0) o->unconverged_for = maxf(o->unconverged_for, p->layer[d]);
    if (o->locked) {
        o->f = o->f_held;
        o->converged = 0;
        smo_open_window(o, 0, 0.0, 0);
        double dv = clipf(o->f * p->inv_m - p->cx_over_m * v * v, -p->a_max, p->a_max);
        o->v = clipf(v + h * dv, 0.0, MAX_SPEED);
        return;
    }
    double rw = p->r * o->w;
    o->deep = fabs(rw - v) > p->deep_slip * maxf(maxf(v, rw), p->low_speed);
    if ((o->deep || !o->anchored) && fabs(o->f) < p->free_roll_force && fabs(T) < p->free_t) {
        o->v = v = rw;
        o->deep = 0;
        o->anchored = 1;
    }
    if (o->deep && smo_unconverged(p, o)) o->anchored = 0;
    double lam2 = o->deep ? 0.0 : p->l2[3 * d] + v * (p->l2[3 * d + 1] + v * p->l2[3 * d + 2]);
    double lam3 = p->l3[2 * d] + v * p->l3[2 * d + 1];
    double dv = clipf(o->f * p->inv_m - p->cx_over_m * v * v + lam2 * s, -p->a_max, p->a_max);
    double v_new = v + h * dv, f_new;
    if (o->deep)
        f_new = o->f + h * lam3 * s;
    else
        f_new = (o->f + h * (p->kappa * (p->r * o->w - v) + o->th1 * v + lam3 * s))
                / (1.0 + h * o->th2 * v);
    double e3 = o->deep ? 0.0 : -p->e3_gain * s;
    double th1 = o->th1 + h * p->q1 * v * e3;
    double th2 = o->th2 - h * p->q2 * v * o->f * e3;
    o->th2 = th2 = clipf(th2, p->theta2_min, p->theta2_max);
    o->v = clipf(v_new, 0.0, MAX_SPEED);
    double f = o->f = clipf(f_new, -p->f_max, p->f_max);
    o->th1 = clipf(th1, th2 * minf(f, 0.0), th2 * maxf(f, 0.0));
    if (!o->deep) o->f_held += h * p->inv_hold * (o->f - o->f_held);
    /* _watch_divergence */
    o->saturated_for = fabs(s) >= 1.0 ? o->saturated_for + h : 0.0;
    o->reset_for = maxf(o->reset_for - h, 0.0);
    if (o->saturated_for > p->divergence_time && has_y) {
        int32_t anchored = o->anchored;
        smo_reset(p, o, y, o->v, o->f_held);
        o->reset_for = p->reset_hold;
        o->anchored = anchored;
    }
}

static void smo_estimate(const smo_params *p, const smo_state *o, wheel_out *e)
{
    double rw = p->radius * o->w, v = o->v;
    int h = 0;
    if (v <= p->valid_v && rw < p->valid_rw) h |= STANDSTILL;
    if (o->locked) h |= LOCKED;
    if (o->since_meas > p->stale[o->design]) h |= STALE;
    if (o->reset_for > 0.0) h |= RESET;
    if (fabs(o->f) >= p->f_max) h |= SATURATED;
    if (smo_unconverged(p, o)) h |= UNCONVERGED;
    if (o->deep || o->locked || !o->anchored) h |= DEAD_RECKONED;
    if (o->initialised && o->anchored && !(h & NOT_VALID)) h |= VALID;
    e->omega = o->w; e->v = v; e->force = o->f;
    e->slip = (rw - v) / maxf(maxf(v, rw), p->low_speed);
    e->theta1 = o->th1; e->theta2 = o->th2; e->health = h;
}

static int smo_trusted(const smo_params *p, const smo_state *o)
{
    return !(o->deep || o->locked || o->since_meas > p->stale[o->design] || o->reset_for > 0.0
             || smo_unconverged(p, o) || !o->anchored);
}

void smo_step(const smo_params *p, smo_state *o, double dt, double y, double torque,
              wheel_out *e)
{ /* SlidingModeObserver.step; y NaN or inf is a missing sample */
    if (!o->initialised) {
        if (!isfinite(y)) {
            o->torque = isfinite(torque) ? torque : 0.0;
            o->since_meas += dt > 0.0 && isfinite(dt) ? dt : 0.0;
            smo_estimate(p, o, e);
            return;
        }
        smo_reset(p, o, clipf(y, 0.0, MAX_SPEED / p->radius), o->v_init, o->f);
        dt = 0.0;
    }
    torque = isfinite(torque) ? clipf(torque, -1e5, 1e5) : o->torque;
    int has_y = isfinite(y);
    y = has_y ? clipf(y, 0.0, MAX_SPEED / p->radius) : NAN;
    if (!(dt > 0.0) || !isfinite(dt)) dt = 0.0;
    if (dt > p->max_gap || (has_y && o->since_meas + dt > p->max_gap)) {
        int32_t integrated = dt <= p->max_gap; /* else the car moved on unobserved */
        smo_reset(p, o, has_y ? y : o->w, o->v, o->f);
        o->reset_for = p->reset_hold;
        o->anchored = integrated;
        dt = 0.0;
    }
    if (dt == 0.0) {
        o->torque = torque;
        if (has_y) o->since_meas = 0.0;
        smo_estimate(p, o, e);
        return;
    }
    double n = ceil(dt / p->max_step - STEP_SLACK); /* observer.py: up to 10 % over is one */
    if (n < 1.0) n = 1.0;
    double h = dt / n;
    for (double k = 1.0; k < n; k += 1.0) smo_substep(p, o, h, NAN);
    smo_substep(p, o, h, y);
    o->torque = torque;
    smo_estimate(p, o, e);
}

static void smo_align(smo_state *o, double v)
{
    if (isfinite(v)) { o->v = clipf(v, 0.0, MAX_SPEED); o->anchored = 1; }
}

static void smo_pull(smo_state *o, double v, double gain)
{
    if (isfinite(v)) o->v = clipf(o->v + gain * (v - o->v), 0.0, MAX_SPEED);
}

/* ---- fixed-point observer: fxp.c behind FixedPointObserver.step's float boundary ---------- */

typedef struct { fxp_gains g; double radius, low_speed, max_step; } fxp_params;

static int32_t qf(double x, int frac)
{ /* observer_fixed.q: rint is Python's round (ties to even) */
    if (!isfinite(x)) return 0;
    x = x * (double)(1LL << frac);
    x = x < 2147483647.0 ? x : 2147483647.0;
    x = x > -2147483648.0 ? x : -2147483648.0;
    return (int32_t)rint(x);
}

static int32_t steps_of(double dt, double h)
{ /* observer_fixed.steps_of */
    return dt > 0.0 && isfinite(dt) ? (int32_t)minf(rint(minf(dt / h, 1e15)), FXP_STEP_CAP) : 0;
}

void fxp_host_init(const fxp_params *p, fxp_state *o) { fxp_init(&p->g, o); }

static void fxp_estimate(const fxp_params *p, const fxp_state *o, wheel_out *e)
{ /* FixedPointObserver.estimate */
    double w = o->w / 65536.0, v = minf(o->v / 65536.0, MAX_SPEED), rw = p->radius * w;
    e->omega = w; e->v = v; e->force = o->f / 16.0;
    e->slip = (rw - v) / maxf(maxf(v, rw), p->low_speed);
    e->theta1 = o->th1 / 16.0; e->theta2 = o->th2 / 65536.0;
    e->health = fxp_health(&p->g, o);
}

static void fxp_step(const fxp_params *p, fxp_state *o, double dt, double wheel_speed,
                     double torque, wheel_out *e)
{ /* FixedPointObserver.step: floats at the boundary, integers through fxp.c */
    int has_y = isfinite(wheel_speed);
    int32_t y = has_y ? qf(wheel_speed, 16) : 0;
    int32_t t_q = isfinite(torque) ? qf(maxf(minf(torque, 1e5), -1e5), 4) : o->torque;
    fxp_step_n(&p->g, o, steps_of(dt, p->max_step), has_y, y, t_q);
    fxp_estimate(p, o, e);
}

/* ---- four wheels and the fused speed (vehicle.py) ---------------------------------------- */

typedef struct {
    double brake_gain, outlier_abs, outlier_rel, speed_time;
    int64_t fixed;
    fxp_fusion fusion_q; /* the fixed observers' fusion (vehicle.FixedFusion) */
} vehicle_params;

typedef struct { double v, v_valid, wheels_used; wheel_out wheel[4]; } vehicle_out;

static double fuse(const double *speed, const int *trusted, int nw, double out_abs,
                   double out_rel, double *used)
{ /* fuse_speed: median-gated mean of the trusted wheels (all wheels when none is) */
    double pool[4], ord[4];
    int n = 0;
    for (int i = 0; i < nw; i++) if (trusted[i]) pool[n++] = speed[i];
    if (n == 0) for (int i = 0; i < nw; i++) pool[n++] = speed[i];
    for (int i = 0; i < n; i++) { /* insertion sort: the same order as sorted() */
        int j = i;
        while (j > 0 && pool[i] < ord[j - 1]) { ord[j] = ord[j - 1]; j--; }
        ord[j] = pool[i];
    }
    double median = n % 2 ? ord[n / 2] : 0.5 * (ord[n / 2 - 1] + ord[n / 2]);
    double gate = maxf(out_abs, out_rel * median), total = 0.0;
    int kept = 0;
    for (int i = 0; i < n; i++)
        if (fabs(pool[i] - median) <= gate) { total += pool[i]; kept++; }
    *used = kept;
    return kept ? total / kept : median;
}

/* One tick of VehicleEstimator.step. ``states`` are 4 smo_state or 4 fxp_state. */
void vehicle_step(const vehicle_params *vp, const void *params, void *states, double dt,
                  const double *wheel_speed, const double *brake_pressure,
                  const double *drive_torque, vehicle_out *out)
{
    double speed[4];
    int trusted[4];
    for (int i = 0; i < 4; i++) {
        double p = isfinite(brake_pressure[i]) ? brake_pressure[i] : 0.0;
        double torque = drive_torque[i] - vp->brake_gain * maxf(p, 0.0);
        wheel_out *e = &out->wheel[i];
        if (vp->fixed) {
            fxp_state *o = (fxp_state *)states + i;
            fxp_step(params, o, dt, wheel_speed[i], torque, e);
            trusted[i] = fxp_trusted(&((const fxp_params *)params)->g, o)
                         && ((int)e->health & (VALID | STANDSTILL));
        } else {
            smo_state *o = (smo_state *)states + i;
            smo_step(params, o, dt, wheel_speed[i], torque, e);
            trusted[i] = smo_trusted(params, o) && ((int)e->health & (VALID | STANDSTILL));
        }
        speed[i] = e->v;
    }
    if (vp->fixed) { /* the integer fusion: vehicle.fuse_fixed */
        int32_t v, used;
        int valid;
        fxp_fuse(&vp->fusion_q, states, trusted,
                 steps_of(dt, ((const fxp_params *)params)->max_step), &v, &used, &valid);
        out->v = v / 65536.0;
        out->wheels_used = used;
        out->v_valid = valid;
    } else {
        out->v = fuse(speed, trusted, 4, vp->outlier_abs, vp->outlier_rel, &out->wheels_used);
        out->v_valid = trusted[0] || trusted[1] || trusted[2] || trusted[3];
    }
    if (out->v_valid && !vp->fixed) {
        double pull = dt > 0.0 ? minf(1.0, dt / vp->speed_time) : 0.0;
        for (int i = 0; i < 4; i++) {
            smo_state *o = (smo_state *)states + i;
            if (!trusted[i]) smo_align(o, out->v);
            else smo_pull(o, out->v, pull);
        }
    }
    if (!out->v_valid) { /* no wheel supports the speed: vehicle.not_valid(e, DEAD_RECKONED) */
        for (int i = 0; i < 4; i++)
            out->wheel[i].health = (double)(((int)out->wheel[i].health & ~VALID) | DEAD_RECKONED);
    }
}

/* The offline replay (replay.estimate_columns): ``n`` rows of ``nw`` (1 or 4) wheels.
 * Inputs are row-major per wheel: omega[i * n + k]; outputs likewise. One wheel has no fusion
 * partner: its own speed is the vehicle speed. ``t_prev`` is the time of the row before the
 * first (a run fed in chunks), NaN for none: the first row's dt is then 0. */
void vehicle_run(const vehicle_params *vp, const void *params, void *states, int64_t nw,
                 int64_t n, double t_prev, const double *t, const double *omega, const double *torque,
                 double *v_hat, double *f_hat, double *v_wheel, double *slip, int64_t *health)
{
    static const double zero[4] = {0.0, 0.0, 0.0, 0.0};
    double ws[4], tq[4], prev = isfinite(t_prev) ? t_prev : n > 0 ? t[0] : 0.0;
    vehicle_out out;
    for (int64_t k = 0; k < n; k++) {
        double dt = t[k] - prev;
        prev = t[k];
        if (nw == 1) {
            int trusted;
            if (vp->fixed) {
                fxp_step(params, states, dt, omega[k], torque[k], &out.wheel[0]);
                trusted = fxp_trusted(&((const fxp_params *)params)->g, states);
            } else {
                smo_step(params, states, dt, omega[k], torque[k], &out.wheel[0]);
                trusted = smo_trusted(params, states);
            }
            if (!trusted) /* every reason has its own bit already */
                out.wheel[0].health = (double)((int)out.wheel[0].health & ~VALID);
            out.v = out.wheel[0].v;
        } else {
            for (int i = 0; i < 4; i++) { ws[i] = omega[i * n + k]; tq[i] = torque[i * n + k]; }
            vehicle_step(vp, params, states, dt, ws, zero, tq, &out);
        }
        v_hat[k] = out.v;
        for (int64_t i = 0; i < nw; i++) {
            f_hat[i * n + k] = out.wheel[i].force;
            v_wheel[i * n + k] = out.wheel[i].v;
            slip[i * n + k] = out.wheel[i].slip;
            health[i * n + k] = (int64_t)out.wheel[i].health;
        }
    }
}

/* Struct sizes, so the ctypes mirror can check its layout at load time. */
int64_t smo_sizeof(int which)
{
    switch (which) {
    case 0: return sizeof(smo_params);
    case 1: return sizeof(smo_state);
    case 2: return sizeof(fxp_params);
    case 3: return sizeof(fxp_state);
    case 4: return sizeof(vehicle_params);
    case 5: return sizeof(vehicle_out);
    default: return -1;
    }
}
