/* The fixed-point estimator's step for one wheel (fxp.h): observer.py's phases in integers
 * (the four wheels and the ECU's boundary are fxp_ecu.c). Integers only; int64 for products and for the sums
 * that take them back to int32 (saturated, as a Cortex-M4's QADD would); no division:
 * fxp_ratio is a Newton reciprocal. Right shifts of negative values are arithmetic (GCC's and
 * every ARM compiler's behaviour). The physics of each phase is in observer.py, the Q formats
 * in fixed.py; tests/fixed_oracle.py is this file's integer oracle.
 */
#include "fxp_ops.h"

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
{ /* round(a 2^shift / d), 0 < d; dn = d 2^k in [2^30, 2^31) */
    int k = 31 - bit_length((uint32_t)d);
    int32_t dn = (int32_t)((uint32_t)d << k);
    /* x ~ 2^60 / dn (1/d' in Q29): x0 = 48/17 - 32/17 d', then x += x (1 - d' x) three times */
    int32_t x = FXP_RECIP_C1 - (int32_t)(((int64_t)FXP_RECIP_C2 * dn) >> 31);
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
{ /* interval.IntervalLearner._learn_interval */
    steps = min64(max64(steps, 1), FXP_LEARN_CAP);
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
{ /* ConsistencyMonitor._open_window */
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

static void forget_ramp(fxp_state *o)
{ /* SlidingModeObserver._forget_ramp (D22) */
    o->ramp_ok = o->ramp_from = 0;
    o->ew = o->ef = o->cw = o->cf = o->ea = 0;
}

RARE static void reset_q(const fxp_gains *g, fxp_state *o, int32_t w, int32_t v, int32_t f)
{ /* SlidingModeObserver.reset */
    o->w = w;
    o->v = clip(v, 0, I32_MAX);
    o->f = o->f_held = o->f_sample = clip(f, -g->f_max, g->f_max);
    o->th1 = g->th1_init;
    o->th2 = g->th2_init;
    o->s = o->saturated_for = o->reset_for = 0;
    o->locked = o->deep = o->free = 0;
    o->y_last = o->has_last = o->converged = o->unconverged_for = 0;
    o->anchored = 1;
    o->t_sample = 0;
    o->sq = o->sq_sample = 0;
    o->dy_sample = o->eq_last = o->eq_steps = o->moving = o->failed = 0;
    o->slip_last = o->slip_dev = o->has_slip = o->steady_last = 0;
    o->v_anchor = o->v; o->v_dyn = o->v_abs = 0;
    open_window(o, 0, 0, 0);
    forget_ramp(o);
}

RARE static void measured_speed(fxp_state *o, int32_t v)
{ /* SlidingModeObserver._measured_speed (D21) */
    o->v_anchor = v; o->v_dyn = o->v_abs = 0;
}

OUTLINE static void dynamics(fxp_state *o, int32_t dv, int32_t size, int32_t h_q24, int32_t cap)
{ /* _dynamics: what the model's dynamics moved the speed by, bounded */
    o->v_dyn = clip((int64_t)o->v_dyn + mul(dv, h_q24, 24), -cap, cap);
    o->v_abs = sat32(min64((int64_t)o->v_abs + mul(size, h_q24, 24), cap));
}

OUTLINE static int disputed(const fxp_gains *g, const fxp_state *o)
{ /* SlidingModeObserver.disputed (D21) */
    int64_t allowed = min64((int64_t)g->v_dispute + mul(g->m_unc, o->v_abs, 16),
                            g->v_dispute_max);
    return abs64((int64_t)o->v - o->v_anchor - o->v_dyn) > allowed;
}

void fxp_init(const fxp_gains *g, fxp_state *o)
{ /* SlidingModeObserver.reset(None) */
    o->initialised = 0;
    o->has_v_init = o->v_init = 0;
    o->car = o->f_car = 0;
    reset_q(g, o, 0, 0, 0);
    o->torque = o->since_meas = 0;
    o->iv1 = o->iv2 = o->ema8 = o->design = o->too_slow = 0;
    o->t_free = 0;
}

static int unconverged(const fxp_state *o)
{ /* SlidingModeObserver.unconverged */
    return !o->converged || o->unconverged_for > 0 || o->too_slow || o->moving || o->failed;
}

RARE static void judge(const fxp_gains *g, fxp_state *o, int64_t dy, int64_t n, int64_t sf,
                  int64_t sf2, int64_t sd, int64_t sd2, int alone)
{ /* ConsistencyMonitor._judge; int64 holds these: |F| <= f_max, |T| <= 1e5 N m, n <= 514 */
    int64_t allowed = g->f_tol * n;
    /* mean error: sum F - (sum (T - fw w)/r - J/(r h) dy), |dy| <= w_max */
    int64_t mean_err = sf - (sd - mul((int32_t)dy, g->k_jr, 28));
    int64_t swing_f = sf2 * n - sf * sf;
    int64_t swing_d = sd2 * n - sd * sd;
    if (abs64(mean_err) + mul((int32_t)abs64(dy), g->k_ju, 28) <= allowed
        && swing_f <= allowed * allowed + swing_d) {
        o->converged = 1;
        o->failed = o->failed && !alone;
    } else {
        o->failed = 1;
    }
}

static int jumped(const fxp_gains *g, const fxp_state *o, int32_t y, int32_t T,
                  int64_t interval)
{ /* SlidingModeObserver._jumped */
    int64_t dy = (int64_t)y - o->y_last;
    return dy > g->jump_w + interval * (g->jump_f + mul(T > 0 ? T : 0, g->jump_t, 24))
           || -dy > g->jump_w + interval * (g->jump_f + mul(T < 0 ? sat32(-(int64_t)T) : 0, g->jump_t, 24))
           || (T < g->free_t && mul(mul(g->r_q16, y, 16), g->jump_k, 16)
                                > o->v + g->jump_v + interval * g->jump_a);
}

static void check_window(const fxp_gains *g, fxp_state *o, int32_t y)
{ /* ConsistencyMonitor._check_window */
    if (!o->has_win || o->win_n > FXP_WINDOW_CAP) {
        open_window(o, 1, y, 0);
        return;
    }
    if (o->win_n >= g->window_steps) {
        judge(g, o, (int64_t)y - o->y_win, o->win_n, o->sf, o->sf2, o->sd, o->sd2, 1);
        open_window(o, 1, y, 1);
    } else if (o->has_prev) {
        judge(g, o, (int64_t)y - o->prev_y, (int64_t)o->prev_n + o->win_n, o->psf + o->sf,
              o->psf2 + o->sf2, o->psd + o->sd, o->psd2 + o->sd2, 0);
    }
}

/* ---- one step h in phases (observer.py's SlidingModeObserver._substep) ------------------- */

INLINE static int64_t advance(const fxp_gains *g, fxp_state *o, int has_y, int32_t *held)
{ /* _advance: steps since the last sample; s is held between samples for tau (D12) */
    int64_t interval = (int64_t)o->since_meas + 1;
    *held = !has_y && o->since_meas < g->hold_steps[o->design];
    o->since_meas = has_y ? 0 : sat32(min64(interval, FXP_STEP_CAP));
    o->unconverged_for = sat32(max64((int64_t)o->unconverged_for - 1, 0));
    return interval;
}

INLINE static void window_sums(const fxp_gains *g, fxp_state *o, int32_t T)
{ /* _window_sums: sum F, F^2, (T - fw w)/r, ((T - fw w)/r)^2 over the window's steps (D15);
   * and the third since the last sample (D20) */
    int64_t tr = (int64_t)mul(T, g->k_ir, 16) - mul(o->w, g->k_fwr, 28);
    o->sq = sat32(o->sq + tr);
    if (!o->has_win) return;
    o->win_n += 1;
    o->sf += o->f;
    o->sf2 += (int64_t)o->f * o->f;
    o->sd += tr;
    o->sd2 += tr * tr;
}

INLINE static int take_sample(const fxp_gains *g, fxp_state *o, int32_t y, int32_t T,
                              int64_t interval)
{ /* _take_sample: a jump starts over from the sample, free rolling (0); else learn */
    if (o->has_last) {
        if (jumped(g, o, y, T, interval)) {
            /* faster than the car: free rolling; slower: the speed kept, dead-reckoned (D18) */
            int32_t ry = mul(y, g->r_q16, 16), slower = ry < o->v;
            reset_q(g, o, y, slower ? o->v : ry, 0);
            o->reset_for = g->reset_steps;
            o->anchored = !slower;
            return 0;
        }
        fxp_learn_interval(interval, &o->iv1, &o->iv2, &o->ema8, &o->design, &o->too_slow);
        o->dy_sample = sat32((int64_t)y - o->y_last); /* the interval's terms (D20) */
        o->sq_sample = o->sq;
    }
    o->y_last = y;
    o->has_last = 1;
    o->sq = 0;
    return 1;
}

INLINE static int lock_or_standstill(const fxp_gains *g, fxp_state *o)
{ /* _lock_or_standstill: r y < lock_speed while v > standstill is a lock; else standstill,
   * w = y, v = r y, F = 0, which ends the step (1) */
    int32_t yl = o->y_last, was_locked = o->locked;
    int slow = o->has_last && yl < g->lock_w;
    o->locked = slow && o->v > g->standstill_v;
    if (o->locked && !was_locked && unconverged(o)) o->anchored = 0;
    if (!slow || o->locked) return 0;
    o->anchored = 1;
    o->w = yl; o->v = mul(yl, g->r_q16, 16); o->f = 0; o->s = 0;
    measured_speed(o, o->v);
    o->converged = 0;
    open_window(o, 0, 0, 0);
    return 1;
}

OUTLINE static void check_slip(const fxp_gains *g, fxp_state *o, int steady)
{ /* _check_slip: the slip's change since the last sample against the estimate's (D37), in
   * Q20 slip; |kappa ds - th2 dF| against th2 f_tol + kappa k dev, as the reference (every
   * product int32 x int32: one SMULL) */
    int32_t rw = mul(g->r_q16, o->y_last, 16);
    int32_t inv = fxp_ratio(1 << 16, sat32(max64(max64(o->v, rw), g->low_v)), 20); /* 2^36 / d */
    int32_t slip = mul(sat32((int64_t)rw - o->v), inv, 16);
    if (o->has_slip && o->v > g->valid_v && !o->deep) {
        int32_t ds = slip - o->slip_last;
        int32_t dev = sat32((int64_t)o->slip_dev + mul(g->slip_floor, inv, 16));
        if (steady && o->steady_last) {
            int64_t gap = abs64((int64_t)g->slip_kappa * ds
                                - (int64_t)o->th2 * (o->f - o->f_sample));
            if (gap > (int64_t)o->th2 * g->f_tol + (int64_t)g->slip_kk * dev) o->moving = 1;
            /* (a tail clipped at 3.75 dev) */
            int32_t a = (int32_t)min64(abs64(ds), ((int64_t)dev * 15) >> 2);
            o->slip_dev = sat32((int64_t)o->slip_dev + mul(a - o->slip_dev, g->slip_learn, 16));
        }
    }
    o->slip_last = slip;
    o->has_slip = 1;
    o->steady_last = steady;
}

INLINE static void check_slew(const fxp_gains *g, fxp_state *o, int64_t interval,
                              int32_t torque_in, int32_t unseen)
{ /* _check_slew: the slew tests on the corrected estimate (D19, D20); torque_in, the
   * sample's own torque, and unseen, how far it may have moved since its frames (D30) */
    int32_t moved = mul(sat32(abs64((int64_t)torque_in - o->t_sample) + unseen), g->k_ir, 16);
    int torque_moved = moved > g->f_slew;
    int half = 2 * interval >= g->window_steps;
    int64_t eq = o->sq_sample - mul(o->dy_sample, g->k_jr, 28); /* mean force x interval */
    /* (the last interval's mean force, eq_last over eq_steps, only where it is used) */
    int64_t off = abs64((int64_t)o->f * interval - eq)
                  + mul((int32_t)abs64(o->dy_sample), g->k_ju, 28);
    int informative = half && o->eq_steps;
    int settled = informative
        && off + (abs64(eq - (int64_t)fxp_ratio(o->eq_last, o->eq_steps, 0) * interval) >> 1)
           <= g->f_tol * interval;
    /* an informative interval must agree with the estimate, moved or not: a torque that moved
     * unseen since its frame (D28) */
    o->moving = torque_moved || (informative && off > g->f_tol * interval)
                || (abs64((int64_t)o->f - o->f_sample) > g->f_slew && !settled);
    if (settled && !torque_moved && interval >= g->window_steps) o->failed = 0;
    check_slip(g, o, moved <= g->f_slew >> 2);
    o->eq_last = sat32(eq);
    o->eq_steps = (int32_t)interval;
    o->f_sample = o->f;
    o->t_sample = torque_in;
}

INLINE static int32_t inject(const fxp_gains *g, fxp_state *o, int has_y, int32_t y, int32_t T,
                             int held, int32_t d)
{ /* _inject: x1^' = -fw/J x1^ - r/J x3^ + T/J + lambda1 s,
   * s = sat((y - x1^) / (lambda1 (tau + h))), implicit; returns s (Q15) */
    int32_t s, w_pred = clip((int64_t)o->w + mul(T, g->k_tj, 24) - mul(o->f, g->k_fj, 24)
                             - mul(o->w, g->k_fw, 24), 0, g->w_max);
    if (o->locked) {
        s = 0;
        o->w = has_y ? y : w_pred;
    } else if (!has_y) {
        s = held ? o->s : 0;
        o->w = clip((int64_t)w_pred + mul(s, g->k_w, 16), 0, g->w_max);
    } else {
        s = clip(mul(y - w_pred, g->k_s[d], 16), -ONE_S, ONE_S);
        o->w = clip((int64_t)w_pred + mul(s, g->k_w, 16), 0, g->w_max);
    }
    o->s = s;
    if (has_y && abs64(s) >= ONE_S)
        o->unconverged_for = sat32(max64(o->unconverged_for, g->hold_steps[d]));
    return s;
}

INLINE static int32_t accel(const fxp_gains *g, int32_t f, int32_t v, int64_t extra)
{ /* x3^/m - cx/m x2^^2 + extra, within +-a_max (Q16 m/s^2) */
    int64_t acc = (int64_t)mul(f, g->k_fm, 16) - mul(mul(v, v, 16), g->k_cx, 24) + extra;
    return clip(acc, -g->a_max, g->a_max);
}

INLINE static void hold_locked(const fxp_gains *g, fxp_state *o, int32_t v)
{ /* _hold_locked: F held from before the lock, x2^' = x3^/m - cx/m x2^^2 */
    o->f = o->f_held;
    o->converged = 0;
    open_window(o, 0, 0, 0);
    int32_t dv = accel(g, o->f, v, 0);
    o->v = clip(v + (int64_t)mul(dv, g->h_q24, 24), 0, I32_MAX);
    dynamics(o, dv, (int32_t)abs64(dv), g->h_q24, g->v_cap);
}

INLINE static int32_t deep_slip(const fxp_gains *g, fxp_state *o, int32_t T, int32_t v)
{ /* _deep_slip: |r w - v| > deep_slip max(v, r w, low_speed); free rolling re-anchors v */
    int32_t rw = mul(g->r_q16, o->w, 16);
    o->deep = abs64((int64_t)rw - v) > mul(g->deep_q16, (int32_t)max64(max64(v, rw), g->low_v),
                                           16);
    /* (a torque so small that the softest road's slip costs at most anchor_error: D24), now
     * and in the mean (D32) */
    int64_t t = max64(abs64(T), abs64(o->t_free));
    int free = abs64(o->f) < g->free_f && t < g->free_t && (t * v >> 4) < g->free_tv;
    if ((o->deep || !o->anchored) && free && o->converged) { /* (a force checked) */
        o->v = v = rw;
        o->deep = 0;
        o->anchored = 1;
    }
    if (o->deep && unconverged(o)) o->anchored = 0;
    o->free = free && !o->deep;
    if (o->free) { /* rolling free: the speed measured, r w (D21, D34) */
        if (o->converged) o->v = v = clip(v + (int64_t)mul(rw - v, g->k_free_v, 16), 0, I32_MAX);
        measured_speed(o, rw);
    }
    return v;
}

INLINE static void update(const fxp_gains *g, fxp_state *o, int32_t s, int32_t d, int32_t v)
{ /* _update: x2^' = -cx/m x2^^2 + x3^/m + lambda2 s, |x2^'| <= a_max;
   * x3^' = kappa (r w - x2^) + th1 x2^ - th2 x2^ x3^ + lambda3 s, implicit in x3^:
   * (1 + h th2 v) F+ = F + h kappa vs + h th1 v + h lambda3 s; past the peak F+ = F + h lambda3 s.
   * lambda2(v) = l2[0] + l2[1] v + l2[2] v^2, lambda3(v) = l3[0] + l3[1] v */
    int32_t rw = mul(g->r_q16, o->w, 16), f_new;
    int64_t vs = (int64_t)rw - v; /* slip velocity r x1^ - x2^ */
    if (!o->converged) measured_speed(o, o->v); /* converging: a first guess corrected (D21) */
    int32_t vv = mul(v, v, 16), fm = mul(o->f, g->k_fm, 16);
    int64_t drag = mul(vv, g->k_cx, 24);
    int32_t lam2 = o->deep ? 0
        : sat32((int64_t)g->l2[3 * d] + mul(v, g->l2[3 * d + 1], 24)
                + mul(vv, g->l2[3 * d + 2], 40));
    int32_t lam3 = sat32((int64_t)g->l3[2 * d] + mul(v, g->l3[2 * d + 1], 32));
    /* the car's force, from the fusion (D34, D21; a lone wheel's own) */
    int32_t fcm = o->car ? mul(o->f_car, g->k_fm, 16) : fm;
    /* (accel(): F_car/m - cx/m x2^^2 + lambda2 s within +-a_max, its terms shared below) */
    int32_t acc = clip(fcm - drag + mul(lam2, s, 15), -g->a_max, g->a_max);
    int32_t v_new = clip(v + (int64_t)mul(acc, g->h_q24, 24), 0, I32_MAX);
    int32_t inj = mul64((int64_t)lam3 * s, g->h_q24, 35); /* lambda3 s h in Q4 */
    if (o->deep) {
        f_new = sat32((int64_t)o->f + inj);
    } else {
        int32_t num = sat32((int64_t)o->f + mul((int32_t)vs, g->k_kappa, 16)
                            + mul(mul(o->th1, v, 16), g->h_q24, 24) + inj);
        int32_t den = sat32(min64((1LL << 16) + mul(mul(o->th2, v, 20), g->h_q24, 20), I32_MAX));
        f_new = fxp_ratio(num, den, 16);
    }
    dynamics(o, clip(fcm - drag, -g->a_max, g->a_max), (int32_t)abs64(fcm), g->h_q24, g->v_cap);
    o->v = v_new;
    o->f = clip(f_new, -g->f_max, g->f_max);
}

INLINE static void adapt(const fxp_gains *g, fxp_state *o, int32_t s, int32_t v, int32_t f_old)
{ /* _adapt: th1^' = q1 x2^ e3, th2^' = -q2 x2^ x3^ e3, e3 = -(J lambda1 / r) s; F0 = th1/th2
   * within [min(F, 0), max(F, 0)]; the force held at lock low-passed */
    int32_t f = o->f;
    int32_t e3 = o->deep ? 0 : sat32(-(int64_t)mul(g->k_e3, s, 15));
    int32_t th1 = sat32((int64_t)o->th1 + mul(mul(v, e3, 16), g->k_q1, 24));
    int32_t th2 = sat32((int64_t)o->th2 - mul(mul(mul(v, f_old, 16), e3, 8), g->k_q2, 24));
    o->th2 = th2 = clip(th2, g->th2_min, g->th2_max);
    o->th1 = clip(th1, mul(th2, f < 0 ? f : 0, 16), mul(th2, f > 0 ? f : 0, 16));
    if (!o->deep) o->f_held = sat32(o->f_held + (int64_t)mul(f - o->f_held, g->k_hold, 16));
}

INLINE static void watch_divergence(const fxp_gains *g, fxp_state *o, int32_t s, int has_y,
                                    int32_t y)
{ /* _watch_divergence: sliding lost for divergence_time restarts w and F from the sample */
    o->saturated_for = abs64(s) >= ONE_S ? sat32((int64_t)o->saturated_for + 1) : 0;
    o->reset_for = sat32(max64((int64_t)o->reset_for - 1, 0));
    if (o->saturated_for > g->divergence_steps && has_y) {
        int32_t anchored = o->anchored, va = o->v_anchor, vd = o->v_dyn, vb = o->v_abs;
        reset_q(g, o, y, o->v, o->f_held);
        o->reset_for = g->reset_steps;
        o->anchored = anchored; o->v_anchor = va; o->v_dyn = vd; o->v_abs = vb;
    }
}

OUTLINE static int32_t mul_o(int32_t a, int32_t b, int shift)
{ /* mul, not inlined: the ramp's products (D22), a few a step, save 450 B of code */
    return mul(a, b, shift);
}

INLINE static int32_t apply_ramp(const fxp_gains *g, fxp_state *o, int64_t interval,
                                 int32_t torque_in, int32_t y)
{ /* _apply_ramp: at a sample y, the interval's torque the ramp from the last sample's, as far
   * as the wheel speed bears it out; returns the torque of the step that ends at it (D22) */
    if (!o->ramp_ok || interval > FXP_DESIGNS) return o->torque;
    int64_t n1 = interval - 1;
    /* the ramp's slope c, Q8 N m a step */
    int32_t c = mul_o(sat32((int64_t)torque_in - o->ramp_from), g->k_recip[n1], 20);
    int32_t dw = sat32((int64_t)o->ew + mul_o(c, o->cw, 8));
    int64_t resid = (int64_t)y - o->w;
    /* the share of the response the sample confirms, Q15 in [0, 1] */
    int32_t share = dw == 0 || resid == 0 || (resid > 0) != (dw > 0) ? 0
        : abs64(resid) >= abs64(dw) ? ONE_S
        : fxp_ratio(sat32(abs64(resid)), sat32(abs64(dw)), 15);
    if (share) {
        int32_t df = sat32((int64_t)o->ef + mul_o(c, o->cf, 8));
        /* the ramp's torque summed, c (n - 1)(n - 2) / 2 */
        int64_t ramp = ((int64_t)c * ((n1 * (n1 - 1)) >> 1)) >> 4;
        o->w = clip((int64_t)o->w + mul_o(share, dw, 15), 0, g->w_max);
        o->f = clip((int64_t)o->f + mul_o(share, df, 15), -g->f_max, g->f_max);
        o->sq = sat32((int64_t)o->sq
                      + mul_o(mul_o(sat32(o->ea + ramp), g->k_ir, 16), share, 15));
    }
    return sat32((int64_t)o->ramp_from + (((int64_t)c * n1) >> 4));
}

OUTLINE static void respond(const fxp_gains *g, const fxp_state *o, int32_t *w, int32_t *f,
                            int32_t torque, int32_t rden)
{ /* one response of _carry_ramp: the step's wheel and force equations linearised, for the
   * torque not held; (x3^' = kappa r w^ + ..., the stiff term implicit, as update()) */
    *w = sat32((int64_t)*w - mul_o(*w, g->k_fw, 24) + mul_o(torque, g->k_tj, 24)
               - mul_o(*f, g->k_fj, 24));
    if (!o->deep)
        *f = mul_o(sat32((int64_t)*f + mul_o(mul_o(g->r_q16, *w, 16), g->k_kappa, 16)), rden, 16);
}

INLINE static void carry_ramp(const fxp_gains *g, fxp_state *o, int has_y, int32_t T,
                              int32_t tau, int32_t torque_in, int done)
{ /* _carry_ramp: the response to the torque not held, to the known difference to the last
   * sample's torque and to a ramp of 1 N m a step (D22) */
    if (!done || has_y) {
        forget_ramp(o);
        if (done) { o->ramp_ok = 1; o->ramp_from = torque_in; }
        return;
    }
    int32_t known = sat32((int64_t)o->ramp_from - T), rden = 0;
    if (!o->deep) { /* (past the peak the force takes no response: no divisor) */
        int32_t den = sat32(min64((1LL << 16) + mul(mul(o->th2, o->v, 20), g->h_q24, 20),
                                  I32_MAX));
        rden = fxp_ratio(1 << 16, den, 16);
    }
    respond(g, o, &o->ew, &o->ef, known, rden);
    respond(g, o, &o->cw, &o->cf, sat32((int64_t)tau << 4), rden);
    o->ea = sat32((int64_t)o->ea + known);
}

INLINE static int phases(const fxp_gains *g, fxp_state *o, int has_y, int32_t y, int32_t T,
                         int32_t torque_in, int32_t unseen)
{ /* _phases: 0 when the step ended early (a jump, a lock, standstill) */
    int32_t held, s, v, f;
    o->free = 0; /* (until deep_slip finds it rolling free) */
    int64_t interval = advance(g, o, has_y, &held);
    window_sums(g, o, T);
    o->t_free = sat32(o->t_free + (int64_t)mul(T - o->t_free, g->k_free, 16)); /* (D32) */
    if (has_y && !take_sample(g, o, y, T, interval)) return 0;
    int32_t d = o->design;
    v = o->v;
    if (lock_or_standstill(g, o)) return 0;
    if (has_y) check_window(g, o, y);
    s = inject(g, o, has_y, y, T, held, d);
    if (o->locked) {
        hold_locked(g, o, v);
        return 0;
    }
    v = deep_slip(g, o, T, v);
    f = o->f;
    update(g, o, s, d, v);
    adapt(g, o, s, v, f);
    if (has_y) check_slew(g, o, interval, torque_in, unseen);
    watch_divergence(g, o, s, has_y, y);
    return 1;
}

static void substep(const fxp_gains *g, fxp_state *o, int has_y, int32_t y, int32_t torque_in,
                    int32_t unseen)
{ /* _substep: one nominal step h, the measurement y (Q16) at its end, with its torque: the
   * interval's torque ramped at a sample, the phases, the ramp's response carried (D22) */
    int32_t T = o->torque, tau = o->since_meas;
    if (has_y && tau > 0) T = apply_ramp(g, o, (int64_t)tau + 1, torque_in, y); /* (0: none) */
    carry_ramp(g, o, has_y, T, tau, torque_in, phases(g, o, has_y, y, T, torque_in, unseen));
}

static void step_q(const fxp_gains *g, fxp_state *o, int32_t n, int has_y, int32_t y,
                   int32_t torque_q4, int32_t unseen_q4)
{ /* SlidingModeObserver.step */
    if (has_y) y = clip(y, 0, g->w_max);
    if (mul((int32_t)abs64((int64_t)torque_q4 - o->t_sample), g->k_ir, 16) > g->f_slew)
        o->moving = 1; /* a torque frame between two wheel speeds (D20) */
    if (n > g->max_gap_steps || (has_y && (int64_t)o->since_meas + n > g->max_gap_steps)) {
        int32_t integrated = n <= g->max_gap_steps;
        reset_q(g, o, has_y ? y : o->w, o->v, o->f);
        o->reset_for = g->reset_steps;
        o->anchored = integrated;
        n = 0;
    }
    for (int32_t k = 1; k < n; k++) substep(g, o, 0, 0, torque_q4, 0); /* n <= max_gap_steps */
    if (n > 0) substep(g, o, has_y, y, torque_q4, unseen_q4); /* (the sample's own: D20, D30) */
    else if (has_y) {
        o->since_meas = 0;
        o->ramp_ok = 1; o->ramp_from = torque_q4;
    }
    o->torque = torque_q4;
}

void fxp_step_n(const fxp_gains *g, fxp_state *o, int32_t n, int has_y, int32_t y,
                int32_t torque_q4, int32_t unseen_q4)
{ /* SlidingModeObserver.step: n in 0..STEP_CAP steps since the last call; the first sample
   * initialises the wheel; unseen_q4 >= 0, the torque's possible move since its frames */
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
    step_q(g, o, n, has_y, y, torque_q4, unseen_q4 > 0 ? unseen_q4 : 0);
}

int32_t fxp_health(const fxp_gains *g, const fxp_state *o)
{ /* SlidingModeObserver.estimate (health) */
    int32_t h = 0;
    if (o->w < g->valid_w) /* (the car that slow too: STANDSTILL; else a coarse reading, D36) */
        h |= o->v <= g->valid_v ? FXP_STANDSTILL : o->locked ? 0 : FXP_UNCONVERGED;
    if (o->locked) h |= FXP_LOCKED;
    if (o->since_meas > g->stale_steps[o->design]) h |= FXP_STALE;
    if (o->reset_for > 0) h |= FXP_RESET;
    if (abs64(o->f) >= g->f_max) h |= FXP_SATURATED;
    if (unconverged(o) || disputed(g, o)) h |= FXP_UNCONVERGED;
    if (o->deep || o->locked || !o->anchored) h |= FXP_DEAD_RECKONED;
    if (o->initialised && o->anchored && !(h & FXP_NOT_VALID)) h |= FXP_VALID;
    return h;
}

int fxp_trusted(const fxp_gains *g, const fxp_state *o)
{ /* SlidingModeObserver.speed_trusted */
    return !(o->deep || o->locked || o->since_meas > g->stale_steps[o->design]
             || o->reset_for > 0 || unconverged(o) || !o->anchored || disputed(g, o));
}

int32_t fxp_slip_q15(const fxp_gains *g, const fxp_state *o)
{ /* (r x1^ - x2^) / max(x2^, r x1^, low_speed) in Q15 */
    int32_t rw = mul(g->r_q16, o->w, 16);
    return fxp_ratio(sat32((int64_t)rw - o->v), sat32(max64(max64(o->v, rw), g->low_v)), 15);
}

