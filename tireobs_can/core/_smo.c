/* Compiled sliding-mode observer: observer.py and observer_fixed.py line by line, in C.
 *
 * The Python classes are the reference; this file is their twin for the 1 kHz tick and the
 * offline replay (loaded with ctypes by kernel.py; no Python API, no allocation, no globals).
 * Float: the same IEEE double operations in the same order (compiled without FMA contraction),
 * so the results are bit for bit those of SlidingModeObserver. Fixed: the same int32 Q formats
 * with int64 products, so the results are bit for bit those of FixedPointObserver.
 * Every comment on the physics is in the Python files; this one only says where C differs.
 */
#include <math.h>
#include <stdint.h>

#define MAX_SPEED 150.0
#define STEP_SLACK 0.1 /* observer.STEP_SLACK */
#define I32_MAX 2147483647LL
#define I32_MIN (-2147483647LL - 1)
#define ONE_S (1LL << 15)
#define DESIGNS 64     /* observer.DESIGNS: gain designs for intervals of 1..64 steps */
#define WINDOW_CAP 256 /* observer.WINDOW_CAP */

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
    int64_t iv1, iv2, ema8;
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

/* SlidingModeObserver._learn_interval and the integers of FixedPointObserver's */
static void learn_interval(int64_t steps, int64_t *iv1, int64_t *iv2, int64_t *ema8,
                           int64_t *design, int *slower_than_designs)
{
    if (steps < 1) steps = 1;
    int64_t a = *iv1 ? *iv1 : steps, b = *iv1 ? *iv2 : steps;
    int64_t lo = a < b ? a : b, hi = a < b ? b : a;
    int64_t median = hi < steps ? hi : steps;
    if (lo > median) median = lo;
    *ema8 = !*iv1 ? steps << 8 : *ema8 + (((steps << 8) - *ema8) >> 2);
    *iv1 = b;
    *iv2 = steps;
    int64_t n = (*ema8 + 128) >> 8;
    if (median > n) n = median;
    if (n < 1) n = 1;
    if (n > DESIGNS) n = DESIGNS;
    *design = n - 1;
    *slower_than_designs = steps > DESIGNS;
}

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
            int64_t design = o->design;
            int slower;
            learn_interval((int64_t)rint(interval / p->max_step), &o->iv1, &o->iv2, &o->ema8,
                           &design, &slower);
            o->design = (int32_t)design;
            o->too_slow = slower;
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

/* ---- fixed-point observer ---------------------------------------------------------------- */

typedef struct { /* FixedGains, then the float parameters the boundary needs */
    int64_t h_q24, k_tj, k_fj, k_fw, k_s[DESIGNS], k_w, r_q16, k_fm, k_cx;
    int64_t l2[3 * DESIGNS], l3[2 * DESIGNS], k_kappa, k_e3;
    int64_t k_q1, k_q2, k_hold, a_max, f_max, th1_lim, th2_min, th2_max, lock_w, standstill_v;
    int64_t low_v, deep_q16, free_f, free_t, w_max, stale_steps[DESIGNS], hold_steps[DESIGNS];
    int64_t divergence_steps, reset_steps, max_gap_steps, k_ir, k_fwr, k_jr, window_steps;
    int64_t f_tol, valid_v, valid_w, jump_w, jump_f, jump_t, jump_v, jump_a, jump_k, f_slew;
    int64_t th1_init, th2_init;
    double radius, low_speed, max_step;
} fxp_params;

typedef struct {
    int64_t w, v, f, f_held, th1, th2, s, torque, since_meas, saturated_for, reset_for;
    int64_t initialised, locked, deep;
    int64_t y_last, has_last, y_win, has_win, win_n, sf, sf2, sd, sd2, converged;
    int64_t unconverged_for, iv1, iv2, ema8, design, has_prev, too_slow, anchored, f_sample;
    int64_t prev[6]; /* the window that closed last: y_win, win_n, sf, sf2, sd, sd2 */
    double v_init;
} fxp_state;

static int64_t sat32(int64_t x) { return x < I32_MIN ? I32_MIN : x > I32_MAX ? I32_MAX : x; }
static int64_t clipi(int64_t x, int64_t lo, int64_t hi) { return x < lo ? lo : x > hi ? hi : x; }
static int64_t maxi(int64_t a, int64_t b) { return b > a ? b : a; }
static int64_t mini(int64_t a, int64_t b) { return b < a ? b : a; }
static int64_t absi(int64_t a) { return a < 0 ? -a : a; }

static int64_t mul(int64_t a, int64_t b, int shift)
{ /* (a * b) >> shift with rounding (arithmetic shift, as Python's), saturated */
    return sat32((a * b + (1LL << (shift - 1))) >> shift);
}

static int64_t qf(double x, int frac)
{ /* observer_fixed.q: rint is Python's round (ties to even) */
    if (!isfinite(x)) return 0;
    x = x * (double)(1LL << frac);
    x = x < 2147483648.0 ? x : 2147483648.0;
    x = x > -2147483648.0 ? x : -2147483648.0;
    return sat32((int64_t)rint(x));
}

static void fxp_open_window(fxp_state *o, int64_t has, int64_t y, int keep)
{
    o->has_prev = keep;
    if (keep) {
        o->prev[0] = o->y_win; o->prev[1] = o->win_n; o->prev[2] = o->sf;
        o->prev[3] = o->sf2; o->prev[4] = o->sd; o->prev[5] = o->sd2;
    }
    o->has_win = has;
    o->y_win = y;
    o->win_n = o->sf = o->sf2 = o->sd = o->sd2 = 0;
}

static void fxp_reset_q(const fxp_params *g, fxp_state *o, int64_t w, int64_t v, int64_t f)
{
    o->w = w;
    o->v = clipi(v, 0, I32_MAX);
    o->f = o->f_held = o->f_sample = clipi(f, -g->f_max, g->f_max);
    o->th1 = g->th1_init;
    o->th2 = g->th2_init;
    o->s = o->saturated_for = o->reset_for = 0;
    o->locked = o->deep = 0;
    o->y_last = o->has_last = o->converged = o->unconverged_for = 0;
    o->anchored = 1;
    fxp_open_window(o, 0, 0, 0);
}

void fxp_init(const fxp_params *g, fxp_state *o)
{ /* FixedPointObserver.reset(None) */
    o->initialised = 0;
    o->v_init = NAN;
    fxp_reset_q(g, o, 0, 0, 0);
    o->torque = o->since_meas = 0;
    o->iv1 = o->iv2 = o->ema8 = o->design = o->too_slow = 0;
}

static void fxp_judge(const fxp_params *g, fxp_state *o, int64_t dy, int64_t n, int64_t sf,
                      int64_t sf2, int64_t sd, int64_t sd2)
{ /* the sums are int64, bounded by WINDOW_CAP steps */
    int64_t allowed = g->f_tol * n;
    int64_t mean_err = sf - (sd - mul(dy, g->k_jr, 28));
    int64_t swing_f = sf2 * n - sf * sf;
    int64_t swing_d = sd2 * n - sd * sd;
    if (absi(mean_err) <= allowed && swing_f <= 2 * (allowed * allowed + swing_d))
        o->converged = 1;
    else
        o->unconverged_for = g->reset_steps;
}

static int fxp_unconverged(const fxp_state *o)
{
    return !o->converged || o->unconverged_for > 0 || o->too_slow;
}

static int fxp_jumped(const fxp_params *g, const fxp_state *o, int64_t y, int64_t T,
                      int64_t interval)
{ /* FixedPointObserver._jumped */
    int64_t dy = y - o->y_last;
    return dy > g->jump_w + interval * (g->jump_f + mul(maxi(T, 0), g->jump_t, 24))
           || -dy > g->jump_w + interval * (g->jump_f + mul(maxi(-T, 0), g->jump_t, 24))
           || (T < g->free_t && mul(mul(g->r_q16, y, 16), g->jump_k, 16)
                                > o->v + g->jump_v + interval * g->jump_a);
}

static void fxp_check_window(const fxp_params *g, fxp_state *o, int64_t y)
{ /* FixedPointObserver._check_window */
    if (!o->has_win || o->win_n > WINDOW_CAP) {
        fxp_open_window(o, 1, y, 0);
        return;
    }
    if (o->win_n >= g->window_steps) {
        fxp_judge(g, o, y - o->y_win, o->win_n, o->sf, o->sf2, o->sd, o->sd2);
        fxp_open_window(o, 1, y, 1);
    } else if (o->has_prev) {
        const int64_t *q = o->prev;
        fxp_judge(g, o, y - q[0], q[1] + o->win_n, q[2] + o->sf, q[3] + o->sf2, q[4] + o->sd,
                  q[5] + o->sd2);
    }
}

static void fxp_substep(const fxp_params *g, fxp_state *o, int has_y, int64_t y)
{
    int64_t T = o->torque, s, d = o->design;
    int held = !has_y && o->since_meas < g->hold_steps[d];
    int64_t interval = o->since_meas + 1;
    o->since_meas = has_y ? 0 : interval;
    o->unconverged_for = maxi(o->unconverged_for - 1, 0);
    if (o->has_win) {
        int64_t tr = mul(T, g->k_ir, 16) - mul(o->w, g->k_fwr, 28);
        o->win_n += 1;
        o->sf += o->f;
        o->sf2 += o->f * o->f;
        o->sd += tr;
        o->sd2 += tr * tr;
    }
    if (has_y) {
        if (o->has_last) {
            if (fxp_jumped(g, o, y, T, interval)) {
                fxp_reset_q(g, o, y, mul(y, g->r_q16, 16), 0);
                o->reset_for = g->reset_steps;
                return;
            }
            int slower;
            learn_interval(interval, &o->iv1, &o->iv2, &o->ema8, &o->design, &slower);
            o->too_slow = slower;
        }
        o->y_last = y;
        o->has_last = 1;
    }
    d = o->design;
    int64_t v = o->v, yl = o->y_last, was_locked = o->locked;
    int slow = o->has_last && yl < g->lock_w;
    o->locked = slow && v > g->standstill_v;
    if (o->locked && !was_locked && fxp_unconverged(o)) o->anchored = 0;
    if (slow && !o->locked) {
        o->anchored = 1;
        o->w = yl; o->v = mul(yl, g->r_q16, 16); o->f = 0; o->s = 0;
        o->converged = 0;
        fxp_open_window(o, 0, 0, 0);
        return;
    }
    if (has_y) {
        fxp_check_window(g, o, y);
        if (absi(o->f - o->f_sample) > g->f_slew)
            o->unconverged_for = maxi(o->unconverged_for, interval);
        o->f_sample = o->f;
    }
    int64_t w_pred = clipi(o->w + mul(T, g->k_tj, 24) - mul(o->f, g->k_fj, 24)
                           - mul(o->w, g->k_fw, 24), 0, g->w_max);
    if (o->locked) {
        s = 0;
        o->w = has_y ? y : w_pred;
    } else if (!has_y) {
        s = held ? o->s : 0;
        o->w = clipi(w_pred + mul(s, g->k_w, 16), 0, g->w_max);
    } else {
        s = clipi(mul(y - w_pred, g->k_s[d], 16), -ONE_S, ONE_S);
        o->w = clipi(w_pred + mul(s, g->k_w, 16), 0, g->w_max);
    }
    o->s = s;
    if (has_y && absi(s) >= ONE_S) o->unconverged_for = maxi(o->unconverged_for, g->hold_steps[d]);
    if (o->locked) {
        o->f = o->f_held;
        o->converged = 0;
        fxp_open_window(o, 0, 0, 0);
        int64_t acc = mul(o->f, g->k_fm, 16) - mul(mul(v, v, 16), g->k_cx, 24);
        o->v = clipi(v + mul(clipi(acc, -g->a_max, g->a_max), g->h_q24, 24), 0, I32_MAX);
        return;
    }
    int64_t rw = mul(g->r_q16, o->w, 16), vs = rw - v;
    o->deep = absi(vs) > mul(g->deep_q16, maxi(maxi(v, rw), g->low_v), 16);
    if ((o->deep || !o->anchored) && absi(o->f) < g->free_f && absi(T) < g->free_t) {
        o->v = v = rw;
        vs = 0;
        o->deep = 0;
        o->anchored = 1;
    }
    if (o->deep && fxp_unconverged(o)) o->anchored = 0;
    int64_t lam2 = o->deep ? 0
        : sat32(g->l2[3 * d] + mul(v, g->l2[3 * d + 1], 24)
                + mul(mul(v, v, 16), g->l2[3 * d + 2], 40));
    int64_t lam3 = g->l3[2 * d] + mul(v, g->l3[2 * d + 1], 32);
    int64_t acc = mul(o->f, g->k_fm, 16) - mul(mul(v, v, 16), g->k_cx, 24) + mul(lam2, s, 15);
    int64_t v_new = clipi(v + mul(clipi(acc, -g->a_max, g->a_max), g->h_q24, 24), 0, I32_MAX);
    int64_t inj = mul(lam3 * s, g->h_q24, 35), f_new;
    if (o->deep) {
        f_new = o->f + inj;
    } else {
        int64_t num = o->f + mul(vs, g->k_kappa, 16) + mul(mul(o->th1, v, 16), g->h_q24, 24)
                      + inj;
        int64_t den = (1LL << 16) + mul(mul(o->th2, v, 20), g->h_q24, 20);
        f_new = (num * 65536) / den; /* C division truncates toward zero: div_trunc */
    }
    int64_t e3 = o->deep ? 0 : -mul(g->k_e3, s, 15);
    int64_t th1 = o->th1 + mul(mul(v, e3, 16), g->k_q1, 24);
    int64_t th2 = o->th2 - mul(mul(mul(v, o->f, 16), e3, 8), g->k_q2, 24);
    o->th2 = th2 = clipi(th2, g->th2_min, g->th2_max);
    o->v = v_new;
    int64_t f = o->f = clipi(sat32(f_new), -g->f_max, g->f_max);
    o->th1 = clipi(th1, mul(th2, mini(f, 0), 16), mul(th2, maxi(f, 0), 16));
    if (!o->deep) o->f_held = sat32(o->f_held + mul(o->f - o->f_held, g->k_hold, 16));
    o->saturated_for = absi(s) >= ONE_S ? o->saturated_for + 1 : 0;
    o->reset_for = maxi(o->reset_for - 1, 0);
    if (o->saturated_for > g->divergence_steps && has_y) {
        int64_t anchored = o->anchored;
        fxp_reset_q(g, o, y, o->v, o->f_held);
        o->reset_for = g->reset_steps;
        o->anchored = anchored;
    }
}

static void fxp_step_q(const fxp_params *g, fxp_state *o, int64_t n, int has_y, int64_t y,
                       int64_t torque_q4)
{
    if (has_y) y = clipi(y, 0, g->w_max);
    if (n > g->max_gap_steps || (has_y && o->since_meas + n > g->max_gap_steps)) {
        int64_t integrated = n <= g->max_gap_steps;
        fxp_reset_q(g, o, has_y ? y : o->w, o->v, o->f);
        o->reset_for = g->reset_steps;
        o->anchored = integrated;
        n = 0;
    }
    for (int64_t k = 1; k < n; k++) fxp_substep(g, o, 0, 0);
    if (n > 0) fxp_substep(g, o, has_y, y);
    else if (has_y) o->since_meas = 0;
    o->torque = torque_q4;
}

static void fxp_estimate(const fxp_params *g, const fxp_state *o, wheel_out *e)
{
    double w = o->w / 65536.0, v = minf(o->v / 65536.0, MAX_SPEED), rw = g->radius * w;
    int h = 0;
    if (o->v <= g->valid_v && o->w < g->valid_w) h |= STANDSTILL;
    if (o->locked) h |= LOCKED;
    if (o->since_meas > g->stale_steps[o->design]) h |= STALE;
    if (o->reset_for > 0) h |= RESET;
    if (absi(o->f) >= g->f_max) h |= SATURATED;
    if (fxp_unconverged(o)) h |= UNCONVERGED;
    if (o->deep || o->locked || !o->anchored) h |= DEAD_RECKONED;
    if (o->initialised && o->anchored && !(h & NOT_VALID)) h |= VALID;
    e->omega = w; e->v = v; e->force = o->f / 16.0;
    e->slip = (rw - v) / maxf(maxf(v, rw), g->low_speed);
    e->theta1 = o->th1 / 16.0; e->theta2 = o->th2 / 65536.0; e->health = h;
}

static int fxp_trusted(const fxp_params *g, const fxp_state *o)
{
    return !(o->deep || o->locked || o->since_meas > g->stale_steps[o->design]
             || o->reset_for > 0 || fxp_unconverged(o) || !o->anchored);
}

void fxp_step(const fxp_params *g, fxp_state *o, double dt, double wheel_speed, double torque,
              wheel_out *e)
{ /* FixedPointObserver.step: floats at the boundary, integers through the kernel */
    int has_y = isfinite(wheel_speed);
    int64_t y = has_y ? qf(wheel_speed, 16) : 0;
    /* round(dt / max_step); bounded first (any n beyond max_gap_steps resets the same way) */
    double nd = dt > 0.0 && isfinite(dt) ? rint(minf(dt / g->max_step, 1e15)) : 0.0;
    int64_t n = (int64_t)nd;
    int64_t t_q = isfinite(torque) ? qf(maxf(minf(torque, 1e5), -1e5), 4) : o->torque;
    if (!o->initialised) {
        if (!has_y) {
            o->torque = t_q;
            o->since_meas += n;
            fxp_estimate(g, o, e);
            return;
        }
        o->initialised = 1;
        int64_t w = clipi(y, 0, g->w_max);
        fxp_reset_q(g, o, w, isfinite(o->v_init) ? qf(o->v_init, 16) : mul(w, g->r_q16, 16),
                    o->f);
        n = 0;
    }
    fxp_step_q(g, o, n, has_y, y, t_q);
    fxp_estimate(g, o, e);
}

static void fxp_align(fxp_state *o, double v)
{
    if (isfinite(v)) { o->v = clipi(qf(v, 16), 0, I32_MAX); o->anchored = 1; }
}

static void fxp_pull(fxp_state *o, double v, double gain)
{
    if (isfinite(v)) o->v = clipi(o->v + mul(qf(v, 16) - o->v, qf(gain, 16), 16), 0, I32_MAX);
}

/* ---- four wheels and the fused speed (vehicle.py) ---------------------------------------- */

typedef struct { double brake_gain, outlier_abs, outlier_rel, speed_time; int64_t fixed; }
    vehicle_params;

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
            trusted[i] = fxp_trusted(params, o) && ((int)e->health & (VALID | STANDSTILL));
        } else {
            smo_state *o = (smo_state *)states + i;
            smo_step(params, o, dt, wheel_speed[i], torque, e);
            trusted[i] = smo_trusted(params, o) && ((int)e->health & (VALID | STANDSTILL));
        }
        speed[i] = e->v;
    }
    out->v = fuse(speed, trusted, 4, vp->outlier_abs, vp->outlier_rel, &out->wheels_used);
    out->v_valid = trusted[0] || trusted[1] || trusted[2] || trusted[3];
    if (out->v_valid) {
        double pull = dt > 0.0 ? minf(1.0, dt / vp->speed_time) : 0.0;
        for (int i = 0; i < 4; i++) {
            if (vp->fixed) {
                fxp_state *o = (fxp_state *)states + i;
                if (!trusted[i]) fxp_align(o, out->v);
                else fxp_pull(o, out->v, pull);
            } else {
                smo_state *o = (smo_state *)states + i;
                if (!trusted[i]) smo_align(o, out->v);
                else smo_pull(o, out->v, pull);
            }
        }
    } else { /* no wheel supports the speed: vehicle.not_valid(e, DEAD_RECKONED) */
        for (int i = 0; i < 4; i++)
            out->wheel[i].health = (double)(((int)out->wheel[i].health & ~VALID) | DEAD_RECKONED);
    }
}

/* The offline replay (replay.estimate_columns): ``n`` rows of ``nw`` (1 or 4) wheels.
 * Inputs are row-major per wheel: omega[i * n + k]; outputs likewise. One wheel has no fusion
 * partner: its own speed is the vehicle speed. */
void vehicle_run(const vehicle_params *vp, const void *params, void *states, int64_t nw,
                 int64_t n, const double *t, const double *omega, const double *torque,
                 double *v_hat, double *f_hat, double *v_wheel, double *slip, int64_t *health)
{
    static const double zero[4] = {0.0, 0.0, 0.0, 0.0};
    double ws[4], tq[4], prev = n > 0 ? t[0] : 0.0;
    vehicle_out out;
    for (int64_t k = 0; k < n; k++) {
        double dt = t[k] - prev;
        prev = t[k];
        if (nw == 1) {
            int trusted;
            if (vp->fixed) {
                fxp_step(params, states, dt, omega[k], torque[k], &out.wheel[0]);
                trusted = fxp_trusted(params, states);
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
