/* The fixed-point estimator's step (fxp.h): observer_fixed.py, vehicle.fuse_speed_q and ecu.py
 * line by line. Integers only; int64 for products and for the sums that take them back to int32
 * (saturated, as a Cortex-M4's QADD would); no division: fxp_ratio is a Newton reciprocal.
 * Right shifts of negative values are arithmetic (GCC's and every ARM compiler's behaviour,
 * and Python's >>). The physics of each line is in observer_fixed.py and observer.py.
 */
#include "fxp.h"

#define I32_MAX 2147483647L
#define I32_MIN (-2147483647L - 1)
#define ONE_S 32768 /* s = 1 in Q15 */
#define RECIP_C1 1515870810 /* 48/17 in Q29: Newton's first guess of 1/d on [0.5, 1) ... */
#define RECIP_C2 1010580540 /* ... minus 32/17 d */
#define LEARN_CAP (1L << 22)  /* IntervalLearner: steps beyond count as this (ema8 in int32) */
#ifdef __GNUC__ /* flash: what runs once a window or a reset is not copied into every caller */
#define RARE __attribute__((cold, noinline))
#define OUTLINE __attribute__((noinline))
#define INLINE __attribute__((always_inline)) inline
#else
#define RARE
#define OUTLINE
#define INLINE inline
#endif

INLINE static int32_t sat32(int64_t x)
{ /* the common case, a value that fits, is one compare of the high word with the low's sign */
    int32_t lo = (int32_t)x;
    return (int64_t)lo == x ? lo : x < 0 ? (int32_t)I32_MIN : (int32_t)I32_MAX;
}
INLINE static int32_t clip(int64_t x, int64_t lo, int64_t hi) { return sat32(x < lo ? lo : x > hi ? hi : x); }
INLINE static int64_t max64(int64_t a, int64_t b) { return b > a ? b : a; }
INLINE static int64_t min64(int64_t a, int64_t b) { return b < a ? b : a; }
INLINE static int64_t abs64(int64_t a) { return a < 0 ? -a : a; }

INLINE static int32_t mul(int32_t a, int32_t b, int shift)
{ /* observer_fixed.mul: (a b) >> shift, rounded, saturated; int32 x int32 is one SMULL */
    return sat32(((int64_t)a * b + (1LL << (shift - 1))) >> shift);
}

INLINE static int32_t mul64(int64_t a, int32_t b, int shift)
{ /* mul for the one product of three (lambda3 s h): |a| < 2^46 */
    return sat32((a * b + (1LL << (shift - 1))) >> shift);
}

static int bit_length(uint32_t d)
{ /* int.bit_length: a five-step binary search (no CLZ needed, bounded) */
    int n = 0;
    if (d >> 16) { d >>= 16; n += 16; }
    if (d >> 8) { d >>= 8; n += 8; }
    if (d >> 4) { d >>= 4; n += 4; }
    if (d >> 2) { d >>= 2; n += 2; }
    if (d >> 1) { d >>= 1; n += 1; }
    return n + (int)d;
}

OUTLINE int32_t fxp_ratio(int32_t a, int32_t d, int shift)
{ /* observer_fixed.ratio: round(a 2^shift / d), 0 < d; dn = d 2^k in [2^30, 2^31) */
    int k = 31 - bit_length((uint32_t)d);
    int32_t dn = (int32_t)((uint32_t)d << k);
    /* x ~ 2^60 / dn (1/d' in Q29): x0 = 48/17 - 32/17 d', then x += x (1 - d' x) three times */
    int32_t x = RECIP_C1 - (int32_t)(((int64_t)RECIP_C2 * dn) >> 31);
    for (int i = 0; i < 3; i++) {
        int32_t e = (1L << 29) - (int32_t)(((int64_t)dn * x) >> 31);
        x += (int32_t)(((int64_t)x * e) >> 29);
    }
    /* a / d = a x 2^(k - 60) */
    int s = 60 - k - shift;
    return sat32(((int64_t)a * x + (1LL << (s - 1))) >> s);
}

void fxp_learn_interval(int64_t steps, int32_t *iv1, int32_t *iv2, int32_t *ema8,
                        int32_t *design, int32_t *too_slow)
{ /* IntervalLearner._learn_interval */
    steps = min64(max64(steps, 1), LEARN_CAP);
    int64_t a = *iv1 ? *iv1 : steps, b = *iv1 ? *iv2 : steps;
    /* median of the last three intervals */
    int64_t median = max64(min64(a, b), min64(max64(a, b), steps));
    /* running mean, steps x 256: ema8 += (steps 256 - ema8) / 4 */
    *ema8 = sat32(!*iv1 ? steps << 8 : *ema8 + (((steps << 8) - *ema8) >> 2));
    *iv1 = sat32(b);
    *iv2 = sat32(steps);
    /* and the interval just ended: its sample is corrected with the design for its length */
    *design = sat32(min64(max64(max64(median, (*ema8 + 128) >> 8), steps), FXP_DESIGNS) - 1);
    *too_slow = steps > FXP_DESIGNS;
}

static void open_window(fxp_state *o, int32_t has, int32_t y, int keep)
{ /* FixedPointObserver._open_window */
    o->has_prev = keep;
    if (keep) {
        o->prev_y = o->y_win; o->prev_n = o->win_n;
        o->psf = o->sf; o->psf2 = o->sf2; o->psd = o->sd; o->psd2 = o->sd2;
    }
    o->has_win = has;
    o->y_win = y;
    o->win_n = 0;
    o->sf = o->sf2 = o->sd = o->sd2 = 0;
}

RARE static void reset_q(const fxp_gains *g, fxp_state *o, int32_t w, int32_t v, int32_t f)
{ /* FixedPointObserver._reset_q */
    o->w = w;
    o->v = clip(v, 0, I32_MAX);
    o->f = o->f_held = o->f_sample = clip(f, -g->f_max, g->f_max);
    o->th1 = g->th1_init;
    o->th2 = g->th2_init;
    o->s = o->saturated_for = o->reset_for = 0;
    o->locked = o->deep = 0;
    o->y_last = o->has_last = o->converged = o->unconverged_for = 0;
    o->anchored = 1;
    open_window(o, 0, 0, 0);
}

void fxp_init(const fxp_gains *g, fxp_state *o)
{ /* FixedPointObserver.reset(None) */
    o->initialised = 0;
    o->has_v_init = o->v_init = 0;
    reset_q(g, o, 0, 0, 0);
    o->torque = o->since_meas = 0;
    o->iv1 = o->iv2 = o->ema8 = o->design = o->too_slow = 0;
}

static int unconverged(const fxp_state *o)
{ /* FixedPointObserver.unconverged */
    return !o->converged || o->unconverged_for > 0 || o->too_slow;
}

RARE static void judge(const fxp_gains *g, fxp_state *o, int64_t dy, int64_t n, int64_t sf,
                  int64_t sf2, int64_t sd, int64_t sd2)
{ /* FixedPointObserver._judge; int64 holds these: |F| <= f_max, |T| <= 1e5 N m, n <= 514 */
    int64_t allowed = g->f_tol * n;
    /* mean error: sum F - (sum (T - fw w)/r - J/(r h) dy), |dy| <= w_max */
    int64_t mean_err = sf - (sd - mul((int32_t)dy, g->k_jr, 28));
    int64_t swing_f = sf2 * n - sf * sf;
    int64_t swing_d = sd2 * n - sd * sd;
    if (abs64(mean_err) <= allowed && swing_f <= 2 * (allowed * allowed + swing_d))
        o->converged = 1;
    else
        o->unconverged_for = g->reset_steps;
}

static int jumped(const fxp_gains *g, const fxp_state *o, int32_t y, int32_t T,
                  int64_t interval)
{ /* FixedPointObserver._jumped */
    int64_t dy = (int64_t)y - o->y_last;
    return dy > g->jump_w + interval * (g->jump_f + mul(T > 0 ? T : 0, g->jump_t, 24))
           || -dy > g->jump_w + interval * (g->jump_f + mul(T < 0 ? sat32(-(int64_t)T) : 0, g->jump_t, 24))
           || (T < g->free_t && mul(mul(g->r_q16, y, 16), g->jump_k, 16)
                                > o->v + g->jump_v + interval * g->jump_a);
}

static void check_window(const fxp_gains *g, fxp_state *o, int32_t y)
{ /* FixedPointObserver._check_window */
    if (!o->has_win || o->win_n > FXP_WINDOW_CAP) {
        open_window(o, 1, y, 0);
        return;
    }
    if (o->win_n >= g->window_steps) {
        judge(g, o, (int64_t)y - o->y_win, o->win_n, o->sf, o->sf2, o->sd, o->sd2);
        open_window(o, 1, y, 1);
    } else if (o->has_prev) {
        judge(g, o, (int64_t)y - o->prev_y, (int64_t)o->prev_n + o->win_n, o->psf + o->sf,
              o->psf2 + o->sf2, o->psd + o->sd, o->psd2 + o->sd2);
    }
}

static void substep(const fxp_gains *g, fxp_state *o, int has_y, int32_t y)
{ /* FixedPointObserver._substep: one nominal step h, the measurement y (Q16) at its end */
    int32_t T = o->torque, s, d = o->design;
    int held = !has_y && o->since_meas < g->hold_steps[d];
    int64_t interval = (int64_t)o->since_meas + 1;
    o->since_meas = has_y ? 0 : sat32(min64(interval, FXP_STEP_CAP));
    o->unconverged_for = sat32(max64((int64_t)o->unconverged_for - 1, 0));
    if (o->has_win) { /* the wheel equation's terms over the window: F and (T - fw w)/r */
        int64_t tr = (int64_t)mul(T, g->k_ir, 16) - mul(o->w, g->k_fwr, 28);
        o->win_n += 1;
        o->sf += o->f;
        o->sf2 += (int64_t)o->f * o->f;
        o->sd += tr;
        o->sd2 += tr * tr;
    }
    if (has_y) {
        if (o->has_last) {
            if (jumped(g, o, y, T, interval)) { /* start over from the sample, free rolling */
                reset_q(g, o, y, mul(y, g->r_q16, 16), 0);
                o->reset_for = g->reset_steps;
                return;
            }
            fxp_learn_interval(interval, &o->iv1, &o->iv2, &o->ema8, &o->design, &o->too_slow);
        }
        o->y_last = y;
        o->has_last = 1;
    }
    d = o->design;
    int32_t v = o->v, yl = o->y_last, was_locked = o->locked;
    int slow = o->has_last && yl < g->lock_w;
    o->locked = slow && v > g->standstill_v;
    if (o->locked && !was_locked && unconverged(o)) o->anchored = 0;
    if (slow && !o->locked) { /* standstill: w = y, v = r y, F = 0 */
        o->anchored = 1;
        o->w = yl; o->v = mul(yl, g->r_q16, 16); o->f = 0; o->s = 0;
        o->converged = 0;
        open_window(o, 0, 0, 0);
        return;
    }
    if (has_y) {
        check_window(g, o, y);
        if (abs64((int64_t)o->f - o->f_sample) > g->f_slew)
            o->unconverged_for = sat32(max64(o->unconverged_for, interval));
        o->f_sample = o->f;
    }
    /* x1^' = -fw/J x1^ - r/J x3^ + T/J + lambda1 s */
    int32_t w_pred = clip((int64_t)o->w + mul(T, g->k_tj, 24) - mul(o->f, g->k_fj, 24)
                          - mul(o->w, g->k_fw, 24), 0, g->w_max);
    if (o->locked) {
        s = 0;
        o->w = has_y ? y : w_pred;
    } else if (!has_y) { /* s held between samples */
        s = held ? o->s : 0;
        o->w = clip((int64_t)w_pred + mul(s, g->k_w, 16), 0, g->w_max);
    } else { /* s = sat((y - x1^) / (lambda1 (tau + h))) */
        s = clip(mul(y - w_pred, g->k_s[d], 16), -ONE_S, ONE_S);
        o->w = clip((int64_t)w_pred + mul(s, g->k_w, 16), 0, g->w_max);
    }
    o->s = s;
    if (has_y && abs64(s) >= ONE_S)
        o->unconverged_for = sat32(max64(o->unconverged_for, g->hold_steps[d]));
    if (o->locked) { /* the force is held; v^ follows it */
        o->f = o->f_held;
        o->converged = 0;
        open_window(o, 0, 0, 0);
        int64_t acc = (int64_t)mul(o->f, g->k_fm, 16) - mul(mul(v, v, 16), g->k_cx, 24);
        o->v = clip(v + (int64_t)mul(clip(acc, -g->a_max, g->a_max), g->h_q24, 24), 0, I32_MAX);
        return;
    }
    int32_t rw = mul(g->r_q16, o->w, 16);
    int64_t vs = (int64_t)rw - v; /* slip velocity r x1^ - x2^ */
    o->deep = abs64(vs) > mul(g->deep_q16, (int32_t)max64(max64(v, rw), g->low_v), 16);
    if ((o->deep || !o->anchored) && abs64(o->f) < g->free_f && abs64(T) < g->free_t) {
        o->v = v = rw; /* free rolling: re-anchor the speed on the wheel */
        vs = 0;
        o->deep = 0;
        o->anchored = 1;
    }
    if (o->deep && unconverged(o)) o->anchored = 0;
    /* lambda2(v) = l2[0] + l2[1] v + l2[2] v^2; lambda3(v) = l3[0] + l3[1] v */
    int32_t lam2 = o->deep ? 0
        : sat32((int64_t)g->l2[3 * d] + mul(v, g->l2[3 * d + 1], 24)
                + mul(mul(v, v, 16), g->l2[3 * d + 2], 40));
    int32_t lam3 = sat32((int64_t)g->l3[2 * d] + mul(v, g->l3[2 * d + 1], 32));
    /* x2^' = -cx/m x2^^2 + x3^/m + lambda2 s, |x2^'| <= a_max */
    int64_t acc = (int64_t)mul(o->f, g->k_fm, 16) - mul(mul(v, v, 16), g->k_cx, 24)
                  + mul(lam2, s, 15);
    int32_t v_new = clip(v + (int64_t)mul(clip(acc, -g->a_max, g->a_max), g->h_q24, 24), 0,
                         I32_MAX);
    /* lambda3 s h in Q4 */
    int32_t inj = mul64((int64_t)lam3 * s, g->h_q24, 35), f_new;
    if (o->deep) {
        f_new = sat32((int64_t)o->f + inj);
    } else {
        /* x3^' = kappa vs - theta2 v x3^ + theta1 v + lambda3 s, implicit in x3^:
         * (1 + h theta2 v) F+ = F + h kappa vs + h theta1 v + inj */
        int32_t num = sat32((int64_t)o->f + mul((int32_t)vs, g->k_kappa, 16)
                            + mul(mul(o->th1, v, 16), g->h_q24, 24) + inj);
        int32_t den = sat32(min64((1LL << 16) + mul(mul(o->th2, v, 20), g->h_q24, 20), I32_MAX));
        f_new = fxp_ratio(num, den, 16);
    }
    /* theta^' = Q Psi^T x3~, Psi = (v, -v x3^), x3~ = -(J lambda1 / r) s */
    int32_t e3 = o->deep ? 0 : sat32(-(int64_t)mul(g->k_e3, s, 15));
    int32_t th1 = sat32((int64_t)o->th1 + mul(mul(v, e3, 16), g->k_q1, 24));
    int32_t th2 = sat32((int64_t)o->th2 - mul(mul(mul(v, o->f, 16), e3, 8), g->k_q2, 24));
    o->th2 = th2 = clip(th2, g->th2_min, g->th2_max);
    o->v = v_new;
    int32_t f = o->f = clip(f_new, -g->f_max, g->f_max);
    /* theta1 within theta2 [min(F, 0), max(F, 0)] */
    o->th1 = clip(th1, mul(th2, f < 0 ? f : 0, 16), mul(th2, f > 0 ? f : 0, 16));
    if (!o->deep) o->f_held = sat32(o->f_held + (int64_t)mul(o->f - o->f_held, g->k_hold, 16));
    o->saturated_for = abs64(s) >= ONE_S ? sat32((int64_t)o->saturated_for + 1) : 0;
    o->reset_for = sat32(max64((int64_t)o->reset_for - 1, 0));
    if (o->saturated_for > g->divergence_steps && has_y) {
        int32_t anchored = o->anchored;
        reset_q(g, o, y, o->v, o->f_held);
        o->reset_for = g->reset_steps;
        o->anchored = anchored;
    }
}

static void step_q(const fxp_gains *g, fxp_state *o, int32_t n, int has_y, int32_t y,
                   int32_t torque_q4)
{ /* FixedPointObserver.step_q */
    if (has_y) y = clip(y, 0, g->w_max);
    if (n > g->max_gap_steps || (has_y && (int64_t)o->since_meas + n > g->max_gap_steps)) {
        int32_t integrated = n <= g->max_gap_steps;
        reset_q(g, o, has_y ? y : o->w, o->v, o->f);
        o->reset_for = g->reset_steps;
        o->anchored = integrated;
        n = 0;
    }
    for (int32_t k = 1; k < n; k++) substep(g, o, 0, 0); /* n <= max_gap_steps: bounded */
    if (n > 0) substep(g, o, has_y, y);
    else if (has_y) o->since_meas = 0;
    o->torque = torque_q4;
}

void fxp_step_n(const fxp_gains *g, fxp_state *o, int32_t n, int has_y, int32_t y,
                int32_t torque_q4)
{ /* FixedPointObserver.step_n: n in 0..STEP_CAP steps since the last call */
    if (!o->initialised) {
        if (!has_y) {
            o->torque = torque_q4;
            o->since_meas = sat32(min64((int64_t)o->since_meas + n, FXP_STEP_CAP));
            return;
        }
        o->initialised = 1;
        int32_t w = clip(y, 0, g->w_max);
        reset_q(g, o, w, o->has_v_init ? o->v_init : mul(w, g->r_q16, 16), o->f);
        n = 0;
    }
    step_q(g, o, n, has_y, y, torque_q4);
}

int32_t fxp_health(const fxp_gains *g, const fxp_state *o)
{ /* FixedPointObserver.health_bits */
    int32_t h = 0;
    if (o->v <= g->valid_v && o->w < g->valid_w) h |= FXP_STANDSTILL;
    if (o->locked) h |= FXP_LOCKED;
    if (o->since_meas > g->stale_steps[o->design]) h |= FXP_STALE;
    if (o->reset_for > 0) h |= FXP_RESET;
    if (abs64(o->f) >= g->f_max) h |= FXP_SATURATED;
    if (unconverged(o)) h |= FXP_UNCONVERGED;
    if (o->deep || o->locked || !o->anchored) h |= FXP_DEAD_RECKONED;
    if (o->initialised && o->anchored
        && !(h & (FXP_STALE | FXP_LOCKED | FXP_STANDSTILL | FXP_RESET | FXP_SATURATED
                  | FXP_UNCONVERGED)))
        h |= FXP_VALID;
    return h;
}

int fxp_trusted(const fxp_gains *g, const fxp_state *o)
{ /* FixedPointObserver.speed_trusted */
    return !(o->deep || o->locked || o->since_meas > g->stale_steps[o->design]
             || o->reset_for > 0 || unconverged(o) || !o->anchored);
}

int32_t fxp_slip_q15(const fxp_gains *g, const fxp_state *o)
{ /* FixedPointObserver.slip_q15: (r x1^ - x2^) / max(x2^, r x1^, low_speed) */
    int32_t rw = mul(g->r_q16, o->w, 16);
    return fxp_ratio(sat32((int64_t)rw - o->v), sat32(max64(max64(o->v, rw), g->low_v)), 15);
}

/* ---- the four wheels' fused speed (vehicle.fuse_speed_q, vehicle.fuse_fixed) ---------------- */

static const int64_t INV_Q30[5] = {0, 1LL << 30, 1LL << 29, 357913941LL, 1LL << 28};

void fxp_fuse(const fxp_fusion *fu, fxp_state *wheels, const int trusted[FXP_WHEELS], int32_t n,
              int32_t *v, int32_t *used, int *valid)
{
    int32_t pool[FXP_WHEELS];
    int np = 0, kept = 0;
    for (int i = 0; i < FXP_WHEELS; i++) if (trusted[i]) pool[np++] = wheels[i].v;
    if (np == 0) for (int i = 0; i < FXP_WHEELS; i++) pool[np++] = wheels[i].v;
    for (int i = 1; i < np; i++) { /* insertion sort in place: integer sums need no order */
        int32_t x = pool[i];
        int j = i;
        while (j > 0 && pool[j - 1] > x) { pool[j] = pool[j - 1]; j--; }
        pool[j] = x;
    }
    int32_t median = np & 1 ? pool[np >> 1]
                           : sat32(((int64_t)pool[(np >> 1) - 1] + pool[np >> 1]) >> 1);
    /* a wheel further than max(outlier_abs, outlier_rel median) from the median is left out */
    int64_t gate = max64(fu->outlier_abs, mul(fu->outlier_rel, median, 16)), total = 0;
    for (int i = 0; i < np; i++)
        if (abs64((int64_t)pool[i] - median) <= gate) { total += pool[i]; kept++; }
    /* the mean of those kept: total x 1/kept (Q30) */
    *v = kept ? sat32((total * INV_Q30[kept] + (1LL << 29)) >> 30) : median;
    *used = kept;
    *valid = trusted[0] || trusted[1] || trusted[2] || trusted[3];
    if (!*valid) return;
    /* one car, one speed: trusted wheels pulled by min(1, n h / speed_time), others aligned */
    int32_t pull = sat32(min64((int64_t)n * fu->k_pull, 1L << 16));
    for (int i = 0; i < FXP_WHEELS; i++) {
        fxp_state *o = &wheels[i];
        if (trusted[i]) {
            o->v = clip(o->v + (int64_t)mul(*v - o->v, pull, 16), 0, I32_MAX);
        } else {
            o->v = clip(*v, 0, I32_MAX);
            o->anchored = 1;
        }
    }
}

/* ---- the ECU's boundary: raw DBC integers in and out (ecu.py) ----------------------------- */

void fxp_ecu_init(const fxp_ecu_gains *c, fxp_state wheels[FXP_WHEELS])
{
    for (int i = 0; i < FXP_WHEELS; i++) fxp_init(&c->obs, &wheels[i]);
}

void fxp_ecu_step(const fxp_ecu_gains *c, fxp_state wheels[FXP_WHEELS], uint32_t dt_us,
                  const int32_t wheel_speed[FXP_WHEELS], const int32_t brake_pressure[FXP_WHEELS],
                  const int32_t drive_torque[FXP_WHEELS], fxp_ecu_out *out)
{ /* EcuEstimator.step_raw */
    const fxp_gains *g = &c->obs;
    /* n = round(dt / h), dt_us k_n >> 32 */
    int32_t n = sat32(min64(((int64_t)dt_us * c->k_n + (1LL << 31)) >> 32, FXP_STEP_CAP));
    int trusted[FXP_WHEELS];
    for (int i = 0; i < FXP_WHEELS; i++) {
        fxp_state *o = &wheels[i];
        int32_t fault = 0, ws = wheel_speed[i], bp = brake_pressure[i], dq = drive_torque[i];
        int has_y = 1;
        if (ws == c->ws_invalid) { has_y = 0; fault |= FXP_SPEED_INVALID; }
        else if (ws < 0 || ws > c->ws_max) { has_y = 0; fault |= FXP_SPEED_RANGE; }
        int bp_bad = bp == c->bp_invalid || bp < 0 || bp > c->bp_max;
        int dq_bad = dq == c->dq_invalid || dq < -c->dq_max || dq > c->dq_max;
        if (bp_bad) fault |= FXP_PRESSURE_FAULT;
        if (dq_bad) fault |= FXP_TORQUE_FAULT;
        /* a value out of range saturates; an invalid one keeps the last torque */
        int held = bp == c->bp_invalid || dq == c->dq_invalid;
        /* T = drive torque - brake gain x pressure, Q4 */
        int32_t torque = held ? o->torque
            : sat32((int64_t)mul(clip(dq, -c->dq_max, c->dq_max), c->k_dq, 8)
                    - mul(clip(bp, 0, c->bp_max), c->k_bp, 8));
        fxp_step_n(g, o, n, has_y, has_y ? mul(ws, c->k_ws, 8) : 0, torque);
        int32_t h = fxp_health(g, o);
        if (fault & (FXP_PRESSURE_FAULT | FXP_TORQUE_FAULT)) h = (h & ~FXP_VALID) | FXP_STALE;
        trusted[i] = fxp_trusted(g, o) && (h & (FXP_VALID | FXP_STANDSTILL));
        out->health[i] = h;
        out->faults[i] = fault;
        out->force[i] = clip(mul(o->f, c->k_fo, 24), -c->force_max, c->force_max);
        out->slip[i] = clip(mul(fxp_slip_q15(g, o), c->k_so, 24), -c->slip_max, c->slip_max);
    }
    int32_t v;
    int valid;
    fxp_fuse(&c->fusion, wheels, trusted, n, &v, &out->wheels_used, &valid);
    out->speed_valid = valid;
    out->speed = valid ? clip(mul(v, c->k_vo, 24), 0, c->speed_max) : c->speed_invalid;
    for (int i = 0; i < FXP_WHEELS; i++) {
        if (!valid) out->health[i] = (out->health[i] & ~FXP_VALID) | FXP_DEAD_RECKONED;
        if (!(out->health[i] & FXP_VALID)) {
            out->force[i] = c->force_invalid;
            out->slip[i] = c->slip_invalid;
        }
    }
}
