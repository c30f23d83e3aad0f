/* The fixed-point estimator's four wheels (fxp.h): the fused speed and the ECU's raw boundary,
 * around the one wheel's step of fxp.c. Integers only, no division (core/ecu.py has the
 * constants; tests/fixed_oracle.py is the integer oracle).
 */
#include "fxp_ops.h"

/* ---- the four wheels' fused speed (vehicle.fuse_speed, VehicleEstimator.step) ------------ */

static const int64_t INV_Q30[5] = {0, 1LL << 30, 1LL << 29, 357913941LL, 1LL << 28};

void fxp_fuse(const fxp_fusion *fu, fxp_state *wheels, const int trusted[FXP_WHEELS], int32_t n,
              int32_t *v, int32_t *used, int *valid)
{
    int32_t pool[FXP_WHEELS];
    int np = 0, kept = 0;
    /* a trusted wheel that rolls free measures the car's speed: those are the speed (D34) */
    for (int i = 0; i < FXP_WHEELS; i++) if (trusted[i] && wheels[i].free) pool[np++] = wheels[i].v;
    if (np == 0) for (int i = 0; i < FXP_WHEELS; i++) if (trusted[i]) pool[np++] = wheels[i].v;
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
    /* the car's force for each wheel's speed dynamics (D21): the mean of the four */
    int64_t f_sum = 0;
    for (int i = 0; i < FXP_WHEELS; i++) f_sum += wheels[i].f;
    int32_t f_car = sat32((f_sum * INV_Q30[FXP_WHEELS] + (1LL << 29)) >> 30);
    for (int i = 0; i < FXP_WHEELS; i++) {
        wheels[i].car = 1;
        wheels[i].f_car = f_car;
    }
    *used = kept;
    *valid = trusted[0] || trusted[1] || trusted[2] || trusted[3];
    if (!*valid) return;
    /* one car, one speed: trusted wheels pulled by min(1, n h / speed_time), others aligned */
    int32_t pull = sat32(min64((int64_t)n * fu->k_pull, 1L << 16));
    /* the trusted wheels' speed dispute and dynamics (D21), handed with their speed */
    int64_t d_sum = 0, a_sum = 0;
    int nt = 0;
    for (int i = 0; i < FXP_WHEELS; i++) {
        if (!trusted[i]) continue;
        d_sum += (int64_t)wheels[i].v - wheels[i].v_anchor - wheels[i].v_dyn;
        a_sum += wheels[i].v_abs;
        nt++;
    }
    int32_t dispute = sat32((d_sum * INV_Q30[nt] + (1LL << 29)) >> 30);
    int32_t size = sat32((a_sum * INV_Q30[nt] + (1LL << 29)) >> 30);
    for (int i = 0; i < FXP_WHEELS; i++) {
        fxp_state *o = &wheels[i];
        if (trusted[i]) {
            o->v = clip(o->v + (int64_t)mul(*v - o->v, pull, 16), 0, I32_MAX);
        } else {
            o->v = clip(*v, 0, I32_MAX);
            o->anchored = 1;
            o->v_anchor = sat32((int64_t)o->v - dispute);
            o->v_dyn = 0;
            o->v_abs = size;
        }
    }
}

/* ---- the ECU's boundary: raw DBC integers in and out (ecu.py's constants) ----------------- */

void fxp_ecu_init(const fxp_ecu_gains *c, fxp_state wheels[FXP_WHEELS])
{
    for (int i = 0; i < FXP_WHEELS; i++) fxp_init(&c->obs, &wheels[i]);
}

void fxp_ecu_step(const fxp_ecu_gains *c, fxp_state wheels[FXP_WHEELS], uint32_t dt_us,
                  const int32_t wheel_speed[FXP_WHEELS], const int32_t brake_pressure[FXP_WHEELS],
                  const int32_t drive_torque[FXP_WHEELS], fxp_ecu_out *out)
{
    const fxp_gains *g = &c->obs;
    /* n = round(dt / h), dt_us k_n >> 32 */
    int32_t n = sat32(min64(((int64_t)dt_us * c->k_n + (1LL << 31)) >> 32, FXP_STEP_CAP));
    int trusted[FXP_WHEELS];
    for (int i = 0; i < FXP_WHEELS; i++) {
        fxp_state *o = &wheels[i];
        int32_t fault = 0, ws = wheel_speed[i], bp = brake_pressure[i], dq = drive_torque[i];
        int has_y = 1;
        if (ws == c->ws_invalid) { has_y = 0; fault |= FXP_FAULT_SPEED_INVALID; }
        else if (ws < 0 || ws > c->ws_max) { has_y = 0; fault |= FXP_FAULT_SPEED_RANGE; }
        int bp_bad = bp == c->bp_invalid || bp < 0 || bp > c->bp_max;
        int dq_bad = dq == c->dq_invalid || dq < -c->dq_max || dq > c->dq_max;
        if (bp_bad) fault |= FXP_FAULT_PRESSURE;
        if (dq_bad) fault |= FXP_FAULT_TORQUE;
        /* a value out of range saturates; an invalid one keeps the last torque */
        int held = bp == c->bp_invalid || dq == c->dq_invalid;
        /* T = drive torque - brake gain x pressure, Q4 */
        int32_t torque = held ? o->torque
            : sat32((int64_t)mul(clip(dq, -c->dq_max, c->dq_max), c->k_dq, 8)
                    - mul(clip(bp, 0, c->bp_max), c->k_bp, 8));
        /* (no torque frames' ages here: the caller's values are the latest, D30's unseen 0) */
        fxp_step_n(g, o, n, has_y, has_y ? mul(ws, c->k_ws, 8) : 0, torque, 0);
        int32_t h = fxp_health(g, o);
        if (fault & (FXP_FAULT_PRESSURE | FXP_FAULT_TORQUE)) h = (h & ~FXP_VALID) | FXP_STALE;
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
