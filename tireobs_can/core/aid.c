/* The accelerometer aid compiled: core/acceleration.py's AccelerationAid, its readable
 * reference, operation for operation in doubles (built with -ffp-contract=off, so every sum
 * and product rounds as Python's floats do: the two give the same bits, tests/core/
 * test_aid_kernel.py). Included by _kernel.c; the docstrings are the reference's.
 *
 * An estimate is a host_vehicle_out; the aid changes its v, v_valid and the wheels' v, slip and
 * health in place (the reference returns a new one).
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>

#include "host_abi.h"
#include "host_ops.h"

static int offset_known(const host_aid_params *p, const host_aid_state *s)
{
    return s->learnt >= p->learn_window
        || (s->learnt >= p->learn_time && s->offset_sigma <= p->offset_sigma);
}

static double clipped(const host_aid_params *p, double b)
{
    return py_min(py_max(b, -p->offset_max), p->offset_max);
}

static void forget(host_aid_state *s)
{
    s->learnt = s->integral = 0.0;
    s->s_t = s->s_r = s->s_rt = s->s_tt = s->s_rr = 0.0;
    s->n_learnt = 0;
    s->offset_sigma = INFINITY;
    s->dead_reckoned = 0.0;
    s->tracking = s->quiet_before = 0;
}

void host_aid_init(const host_aid_params *p, host_aid_state *s)
{
    (void)p;
    s->a = NAN;
    for (int i = 0; i < FXP_WHEELS; i++) {
        s->latest_wheel_speed[i] = NAN;
        s->torque_lp[i] = 0.0;
    }
    s->a_lp = 0.0;
    s->since = INFINITY;
    s->v = s->offset = 0.0;
    forget(s);
    s->w_prev = 0.0;
    s->prev_valid = 0;
    s->disagree_for = 0.0;
    s->lp_force = s->lp_ma = 0.0;
    s->bad_for = s->good_for = 0.0;
    s->since_bad = INFINITY;
    s->balance_ok = 1;
    s->primed = 0;
    s->v_free = 0.0;
    s->since_free = INFINITY;
}

static void learn(const host_aid_params *p, host_aid_state *s, double dt, double a, double dv)
{
    s->integral += dt * a - dv;
    s->learnt += dt;
    s->s_t += s->learnt;
    s->s_r += s->integral;
    s->s_rt += s->integral * s->learnt;
    s->s_tt += s->learnt * s->learnt;
    s->s_rr += s->integral * s->integral;
    int64_t n = ++s->n_learnt;
    double sxx = s->s_tt - s->s_t * s->s_t / (double)n;
    double sxy = s->s_rt - s->s_t * s->s_r / (double)n;
    s->offset = clipped(p, sxx > 0.0 ? sxy / sxx : 0.0);
    if (n < 4 || sxx <= 0.0) {
        s->offset_sigma = INFINITY;
    } else {
        double sse = py_max(s->s_rr - s->s_r * s->s_r / (double)n - sxy * sxy / sxx, 0.0);
        s->offset_sigma = sqrt(sse / (double)(n - 2) / sxx);
    }
}

static int rolls_free(double torque, double v, const host_aid_params *p)
{ /* params.rolls_free (D24, D32) */
    return torque < p->free_t && torque * v < p->free_tv;
}

static double rolling_free(const host_aid_params *p, host_aid_state *s, double dt,
                           const host_vehicle_out *est, const double *wheel_speed,
                           const double *torque)
{
    if (!torque) return NAN;
    double k = dt > 0.0 ? py_min(1.0, dt / p->free_time) : 0.0;
    double total = 0.0, lo = INFINITY, hi = -INFINITY;
    int n = 0;
    for (int i = 0; i < FXP_WHEELS; i++) {
        double T = isfinite(torque[i]) ? torque[i] : s->torque_lp[i];
        s->torque_lp[i] += k * (T - s->torque_lp[i]);
        double w = wheel_speed[i];
        if (isfinite(w) && rolls_free(py_max(fabs(T), fabs(s->torque_lp[i])), est->v, p)) {
            total += w;
            n++;
            lo = py_min(lo, w);
            hi = py_max(hi, w);
        }
    }
    if (n == 0 || hi - lo > p->rolling_slip * py_max(hi, p->low_speed / p->radius)) return NAN;
    return p->radius * total / (double)n;
}

static int slipped(const host_aid_params *p, host_aid_state *s, double dt, double a,
                   const host_vehicle_out *est, double free_speed)
{
    if (isfinite(free_speed)) {
        s->v_free = free_speed;
        s->since_free = 0.0;
        return 0;
    }
    if (!isfinite(s->since_free)) return 0;
    int known = offset_known(p, s);
    double sigma = known ? py_max(s->offset_sigma, 2.0 * p->learn_speed_error / s->learnt)
                         : INFINITY;
    double b = known ? s->offset : 0.0;
    s->v_free = py_max(s->v_free + dt * (a - b), 0.0);
    s->since_free += dt;
    double doubt = (p->agree_rate + py_min(sigma, p->offset_prior)) * s->since_free;
    double d = fabs(est->v - s->v_free);
    if (!(est->v_valid != 0.0 && d > p->free_agree)) return 0;
    if (d + doubt > p->speed_bound) return 2; /* (the speed itself not vouched for) */
    return d > p->free_agree + doubt;
}

static void set_speed(const host_aid_params *p, host_vehicle_out *est, const double *wheel_speed,
                      int dead_reckoned, double v)
{ /* _speed: the estimate with v and the slips it gives; dead-reckoned, never VALID */
    for (int i = 0; i < FXP_WHEELS; i++) {
        host_wheel_out *e = &est->wheel[i];
        double rw = p->radius * wheel_speed[i];
        if (isfinite(rw)) e->slip = (rw - v) / py_max(py_max(v, rw), p->low_speed);
        int h = (int)e->health;
        if (dead_reckoned)
            h = (h & ~FXP_VALID) | FXP_DEAD_RECKONED | ((h & FXP_VALID) ? FXP_UNCONVERGED : 0);
        e->health = (double)h;
        e->v = v;
    }
    est->v = v;
    est->v_valid = (est->v_valid != 0.0 && !dead_reckoned) ? 1.0 : 0.0;
}

static void withdraw(host_vehicle_out *est)
{ /* every force's VALID withdrawn (UNCONVERGED: not known to be right), where one is */
    int any = 0;
    for (int i = 0; i < FXP_WHEELS; i++) any |= (int)est->wheel[i].health & FXP_VALID;
    if (!any) return;
    for (int i = 0; i < FXP_WHEELS; i++)
        est->wheel[i].health = (double)(((int)est->wheel[i].health & ~FXP_VALID)
                                        | FXP_UNCONVERGED);
}

static int all_valid(const host_vehicle_out *est)
{
    for (int i = 0; i < FXP_WHEELS; i++)
        if (!((int)est->wheel[i].health & FXP_VALID)) return 0;
    return 1;
}

static void balance(const host_aid_params *p, host_aid_state *s, double dt, double a,
                    host_vehicle_out *est)
{
    s->since_bad += dt;
    if (est->v < p->min_speed || !all_valid(est)) {
        s->primed = 0;
        s->bad_for = 0.0;
        if (s->since_bad > p->balance_memory) s->balance_ok = 1;
        if (!s->balance_ok) withdraw(est);
        return;
    }
    double force = 0.0;
    for (int i = 0; i < FXP_WHEELS; i++) force += est->wheel[i].force;
    double v = est->v;
    int first = !s->primed;
    double k = first ? 1.0 : py_min(1.0, dt / p->balance_time);
    s->primed = 1;
    double ma = p->mass * a;
    s->lp_force += k * (force - s->lp_force);
    s->lp_ma += k * (p->mass * a + p->drag * v * v + p->rolling - s->lp_ma);
    if (fabs(s->lp_force - s->lp_ma) > p->balance_abs + p->balance_rel * fabs(ma)) {
        s->bad_for += dt;
        s->good_for = 0.0;
        if (first || s->bad_for >= p->balance_hold) {
            s->balance_ok = 0;
            s->since_bad = 0.0;
        }
    } else {
        s->good_for += dt;
        s->bad_for = 0.0;
        if (s->good_for >= p->balance_clear) s->balance_ok = 1;
    }
    if (!s->balance_ok) withdraw(est);
}

/* AccelerationAid.reading(a_reading) then .step(dt, est, wheel_speed, torque): a_reading NaN
 * is no new reading, torque NULL no known torque (no D33). */
void host_aid_step(const host_aid_params *p, host_aid_state *s, double dt, double a_reading,
                   host_vehicle_out *est, const double *wheel_speed, const double *torque)
{
    if (isfinite(a_reading)) {
        s->a = a_reading;
        s->since = 0.0;
    }
    s->since += dt;
    double free_speed = rolling_free(p, s, dt, est, wheel_speed, torque);
    int fresh = s->since <= p->stale;
    if (!fresh || dt <= 0.0) {
        if (!fresh) {
            forget(s);
            s->since_free = INFINITY;
        }
        s->prev_valid = est->v_valid != 0.0;
        return;
    }
    double a = s->a;
    int slip = slipped(p, s, dt, a, est, free_speed);
    if (s->prev_valid)
        s->a_lp += py_min(1.0, dt / p->steady_time) * (a - s->a_lp);
    else
        s->a_lp = a;
    double dr = s->dead_reckoned;
    int v_valid = est->v_valid != 0.0;
    if (v_valid && dr > 0.0 && fabs(est->v - s->v) > p->agree + p->agree_rate * dr) {
        s->disagree_for += dt;
        if (s->disagree_for < p->retake_time && dr < p->dead_reckon_max) {
            s->v = py_max(s->v + dt * (a - s->offset), 0.0);
            s->dead_reckoned += dt;
            s->prev_valid = v_valid;
            set_speed(p, est, wheel_speed, 1, s->v);
            withdraw(est);
            return;
        }
    }
    s->disagree_for = 0.0;
    double v_kernel = est->v;
    double w_max = wheel_speed[0], w_min = wheel_speed[0];
    for (int i = 1; i < FXP_WHEELS; i++) { /* (Python's max and min of a list, NaN alike) */
        w_max = py_max(w_max, wheel_speed[i]);
        w_min = py_min(w_min, wheel_speed[i]);
    }
    double spread = p->radius * (w_max - w_min);
    int quiet = v_valid && spread <= p->rolling_slip * py_max(v_kernel, p->low_speed)
        && (!torque || fabs(v_kernel - free_speed) <= p->rolling_slip * v_kernel)
        && fabs(a - (s->learnt >= p->learn_time ? s->offset : 0.0)) <= p->quiet_accel
        && fabs(a - s->a_lp) <= p->steady;
    double dv = v_kernel - s->w_prev;
    if (quiet && s->learnt < p->learn_window && s->quiet_before
        && fabs(dv) <= 2.0 * p->quiet_accel * dt + p->jump)
        learn(p, s, dt, a, dv);
    s->quiet_before = quiet;
    s->w_prev = v_kernel;
    if (v_valid) {
        int rolling = 1;
        for (int i = 0; i < FXP_WHEELS; i++)
            rolling = rolling && fabs(est->wheel[i].slip) <= p->rolling_slip;
        if (!offset_known(p, s) || !s->tracking) {
            s->v = v_kernel;
        } else {
            double e = v_kernel - s->v;
            s->v += dt * (a - s->offset + 2.0 * p->wn * e);
            if (rolling && s->learnt >= p->learn_window)
                s->offset = clipped(p, s->offset - dt * p->wn * p->wn * e);
        }
        s->dead_reckoned = 0.0;
        s->tracking = 1;
        if (!rolling && s->learnt >= p->learn_window) set_speed(p, est, wheel_speed, 0, s->v);
    } else if (offset_known(p, s) && s->tracking) {
        s->v = py_max(s->v + dt * (a - s->offset), 0.0);
        s->dead_reckoned += dt;
        set_speed(p, est, wheel_speed, 1, s->v);
        if (s->dead_reckoned >= p->dead_reckon_max) s->tracking = 0;
    }
    s->prev_valid = est->v_valid != 0.0;
    balance(p, s, dt, a, est);
    if (slip) {
        if (offset_known(p, s))
            set_speed(p, est, wheel_speed, 1, s->v_free);
        else { /* the wheels' speed stays; past speed_bound it is not VALID either */
            withdraw(est);
            if (slip == 2) est->v_valid = 0.0;
        }
    }
}

/* aid_columns: host_aid_step over a run's rows, in place. accel one reading a row (NaN: none
 * new); omega, torque (NULL: none), v_wheel, F_hat, slip, health (4, n) row-major per wheel;
 * the measured wheel speeds held between rows as the daemon holds its latest frame. t_prev
 * the time of the row before the first, NaN for none. */
void host_aid_run(const host_aid_params *p, host_aid_state *s, int64_t n, double t_prev,
                  const double *t, const double *accel, const double *omega,
                  const double *torque, double *v_hat, uint8_t *v_valid, double *f_hat,
                  double *v_wheel, double *slip, int64_t *health)
{
    double prev = isfinite(t_prev) ? t_prev : n > 0 ? t[0] : 0.0, tq[FXP_WHEELS];
    double *latest = s->latest_wheel_speed;
    host_vehicle_out est;
    for (int64_t k = 0; k < n; k++) {
        est.v = v_hat[k];
        est.v_valid = v_valid[k] ? 1.0 : 0.0;
        est.wheels_used = FXP_WHEELS;
        for (int i = 0; i < FXP_WHEELS; i++) {
            double w = omega[i * n + k];
            if (isfinite(w)) latest[i] = w;
            host_wheel_out *e = &est.wheel[i];
            e->omega = latest[i];
            e->v = v_wheel[i * n + k];
            e->force = f_hat[i * n + k];
            e->slip = slip[i * n + k];
            e->theta1 = e->theta2 = 0.0;
            e->health = (double)health[i * n + k];
            if (torque) tq[i] = torque[i * n + k];
        }
        host_aid_step(p, s, t[k] - prev, accel[k], &est, latest, torque ? tq : NULL);
        prev = t[k];
        v_hat[k] = est.v;
        v_valid[k] = est.v_valid != 0.0;
        for (int i = 0; i < FXP_WHEELS; i++) {
            v_wheel[i * n + k] = est.wheel[i].v;
            slip[i * n + k] = est.wheel[i].slip;
            health[i * n + k] = (int64_t)est.wheel[i].health;
        }
    }
}
