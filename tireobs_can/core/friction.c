/* The road's grip compiled: core/friction.py's FrictionEstimator, its readable reference,
 * operation for operation in doubles (built with -ffp-contract=off: the same bits,
 * tests/core/test_friction.py). Included by _kernel.c; the docstrings are the reference's.
 * The curve family's tables are computed once in Python (curve_family) and passed in.
 */
#include <math.h>
#include <stdint.h>

#include "host_abi.h"
#include "host_ops.h"

enum { MU_UNKNOWN = 0, MU_ESTIMATED = 1, MU_MEASURED = 2 };
#define F_NO_USE (FXP_STALE | FXP_STANDSTILL | FXP_RESET)
#define F_NO_FIT (FXP_LOCKED | FXP_DEAD_RECKONED)
#define FRICTION_NSUMS 6 /* friction.py's sums: r^2, r g, r, g^2, g, 1 */

void host_friction_init(const host_friction_params *p, host_friction_state *s)
{
    for (int i = 0; i < FRICTION_SUMS; i++) s->sums[i] = 0.0;
    for (int i = 0; i < FXP_WHEELS; i++) {
        s->weight[i] = s->reached[i] = s->reached_slip[i] = s->since[i] = s->pending[i] = 0.0;
        s->since_judged[i] = s->since_fitted[i] = s->since_peak[i] = INFINITY;
        s->last_slip[i] = s->last_mu[i] = NAN;
        s->mu_used[i] = s->mu_max[i] = s->mu_lo[i] = s->mu_hi[i] = NAN;
        s->state[i] = MU_UNKNOWN;
        s->best[i] = -1;
        s->recent_z[i] = s->recent_w[i] = 0.0;
    }
    s->v_prev = NAN;
    s->a_est = 0.0;
    (void)p;
}

static double *friction_sums(const host_friction_params *p, host_friction_state *s, int i,
                             int which)
{
    (void)p;
    return s->sums + (i * FRICTION_NSUMS + which) * FRICTION_CURVES;
}

static void friction_forget(const host_friction_params *p, host_friction_state *s, int i)
{
    for (int j = 0; j < FRICTION_NSUMS; j++) {
        double *sm = friction_sums(p, s, i, j);
        for (int k = 0; k < p->n_curves; k++) sm[k] = 0.0;
    }
    s->weight[i] = 0.0;
    s->best[i] = -1;
    s->recent_z[i] = s->recent_w[i] = 0.0;
}

static double friction_forgetting(const host_friction_params *p, host_friction_state *s, int i)
{ /* FrictionEstimator._forgetting */
    double t = s->pending[i];
    s->pending[i] = 0.0;
    if (s->weight[i] == 0.0) return 0.0;
    double a = exp(-t / p->fit_time);
    s->weight[i] *= a;
    if (s->weight[i] < p->forget_weight) {
        s->weight[i] = 0.0;
        return 0.0;
    }
    return a;
}

static void friction_age(const host_friction_params *p, host_friction_state *s, int i)
{
    double a = friction_forgetting(p, s, i);
    if (a != 1.0) {
        for (int j = 0; j < FRICTION_NSUMS; j++) {
            double *sm = friction_sums(p, s, i, j);
            for (int k = 0; k < p->n_curves; k++) sm[k] *= a;
        }
    }
}

static void friction_unknown(host_friction_state *s, int i)
{
    s->state[i] = MU_UNKNOWN;
    s->mu_max[i] = s->mu_lo[i] = s->mu_hi[i] = NAN;
}

static void friction_sample(const host_friction_params *p, host_friction_state *s, int i,
                            double m, double sl, int same_sign, double w, double interval,
                            double sigma_s)
{
    if (m < p->min_mu || !same_sign || sl >= p->slip_max) return;
    double ds = isfinite(s->last_slip[i]) ? fabs(sl - s->last_slip[i]) : 0.0;
    double dm = isfinite(s->last_mu[i]) ? fabs(m - s->last_mu[i]) : 0.0;
    double x = sl / p->slip_step;
    int j = (int)x;
    j = j < p->n_slips - 2 ? j : p->n_slips - 2;
    double fr = x - (double)j;
    double ss = sigma_s * sigma_s + ds * ds;
    double *srr = friction_sums(p, s, i, 0), *srg = friction_sums(p, s, i, 1);
    double *sr = friction_sums(p, s, i, 2), *sgg = friction_sums(p, s, i, 3);
    double *sg = friction_sums(p, s, i, 4), *s1 = friction_sums(p, s, i, 5);
    double a = friction_forgetting(p, s, i);
    for (int k = 0; k < p->n_curves; k++) {
        const double *mu = p->mu + k * p->n_slips;
        double f = mu[j] + fr * (mu[j + 1] - mu[j]);
        double g = p->slope[k * p->n_slips + j];
        double r = m - f;
        double wv = w / (p->sigma_mu * p->sigma_mu + dm * dm + (g * g) * ss);
        srr[k] = srr[k] * a + wv * (r * r);
        srg[k] = srg[k] * a + wv * (r * g);
        sr[k] = sr[k] * a + wv * r;
        sgg[k] = sgg[k] * a + wv * (g * g);
        sg[k] = sg[k] * a + wv * g;
        s1[k] = s1[k] * a + wv;
    }
    s->weight[i] += w;
    s->since_fitted[i] = 0.0;
    int kb = s->best[i];
    if (kb >= 0) { /* the last judgement's curve against this sample, offsets as variance */
        const double *mu = p->mu + kb * p->n_slips;
        double f = mu[j] + fr * (mu[j + 1] - mu[j]);
        double g = p->slope[kb * p->n_slips + j];
        double r = m - f;
        double z = r * r / (p->sigma_mu * p->sigma_mu + dm * dm + (g * g) * ss
                            + p->force_offset * p->force_offset
                            + (g * g) * (p->slip_offset * p->slip_offset));
        double b = exp(-interval / p->recent_time);
        s->recent_z[i] = s->recent_z[i] * b + w * z;
        s->recent_w[i] = s->recent_w[i] * b + w;
        if (s->recent_w[i] >= 1.0 && s->recent_z[i] > p->recent_misfit * s->recent_w[i]) {
            friction_forget(p, s, i); /* the road changed under the wheel: start over */
            s->reached[i] = 0.0;
        }
    }
    if (m > s->reached[i]) {
        s->reached[i] = m;
        s->reached_slip[i] = sl;
    }
    if (m >= s->reached[i] - p->peak_tol) s->since_peak[i] = 0.0; /* the peak seen again */
}

static void friction_judge(const host_friction_params *p, host_friction_state *s, int i)
{
    const double *rr = friction_sums(p, s, i, 0), *rg = friction_sums(p, s, i, 1);
    const double *r1 = friction_sums(p, s, i, 2), *gg = friction_sums(p, s, i, 3);
    const double *g1 = friction_sums(p, s, i, 4), *n1 = friction_sums(p, s, i, 5);
    double score[FRICTION_CURVES];
    int best = 0;
    if (p->n_curves <= 0) {
        friction_unknown(s, i);
        return;
    }
    for (int k = 0; k < p->n_curves; k++) {
        double m00 = gg[k] + 1.0 / (p->slip_offset * p->slip_offset);
        double m11 = n1[k] + 1.0 / (p->force_offset * p->force_offset);
        double det = m00 * m11 - g1[k] * g1[k];
        score[k] = rr[k] - (m11 * (rg[k] * rg[k]) - 2.0 * (g1[k] * (rg[k] * r1[k]))
                            + m00 * (r1[k] * r1[k])) / det;
        if (score[k] < score[best]) best = k;
    }
    int first = -1, last = -1;
    for (int k = 0; k < p->n_curves; k++) {
        if (score[k] <= score[best] + p->chi2) {
            if (first < 0) first = k;
            last = k;
        }
    }
    double half = 0.5 * p->d_step;
    double lo = py_max(p->d[first] - half,
                       s->reached[i] - 2.0 * (p->sigma_mu + p->force_offset));
    double hi = p->d[last] + half;
    if (score[best] > p->misfit * s->weight[i] + p->chi2 || lo > hi) {
        friction_forget(p, s, i);
        s->reached[i] = 0.0;
        friction_unknown(s, i);
        return;
    }
    if (s->weight[i] < p->min_weight || hi - lo > p->width_max) {
        friction_unknown(s, i);
        return;
    }
    s->best[i] = best;
    double d_best = py_min(py_max(p->d[best], lo), hi);
    s->state[i] = hi - s->reached[i] <= p->peak_tol && s->since_peak[i] <= p->measured_time
                  && s->reached_slip[i] >= p->peak_fraction * p->peak_slip[best]
                  ? MU_MEASURED : MU_ESTIMATED;
    s->mu_max[i] = d_best;
    s->mu_lo[i] = lo;
    s->mu_hi[i] = hi;
}

static double friction_accel(const host_friction_params *p, host_friction_state *s, double dt,
                             double v, double accel)
{
    if (!isnan(s->v_prev) && dt > 0.0)
        s->a_est += ((v - s->v_prev) / dt - s->a_est) * py_min(1.0, dt / p->accel_time);
    s->v_prev = v;
    return isfinite(accel) ? accel : s->a_est;
}

void host_friction_step(const host_friction_params *p, host_friction_state *s, double dt,
                        const double *force, const double *wheel_speed, const double *health,
                        double v, double accel)
{
    double a = friction_accel(p, s, dt, v, accel);
    double transfer = -p->mass * a * p->cog_height / (2.0 * p->wheelbase);
    int measured = p->wheels == 1;
    for (int i = 0; i < p->wheels; i++) { /* a wheel rolling free measures the speed (D34) */
        double f = fabs(force[i]) / p->normal_load;
        measured = measured || (f < p->free_mu && !((int)health[i] & (F_NO_USE | F_NO_FIT)));
    }
    double sigma_s = (measured ? p->sigma_v : p->sigma_v_unmeasured) / py_max(v, p->min_speed);
    for (int i = 0; i < p->wheels; i++) {
        double fz = p->normal_load + ((i < 2 || p->wheels == 1) ? transfer : -transfer);
        fz = py_max(fz, 0.1 * p->normal_load);
        double mu = force[i] / fz;
        s->mu_used[i] = mu;
        int h = (int)health[i];
        s->pending[i] += dt; /* the forgetting, applied when the sums are next used */
        s->since_judged[i] += dt;
        s->since_fitted[i] += dt;
        s->since_peak[i] += dt;
        s->reached[i] = py_max(0.0, s->reached[i] - p->hold_decay * dt);
        int usable = !(h & F_NO_USE) && v >= p->min_speed && isfinite(mu);
        s->since[i] += dt;
        double rw = p->radius * wheel_speed[i];
        int sampled = isfinite(rw) && s->since[i] >= p->take_every;
        if (sampled) {
            double interval = s->since[i];
            double w = py_min(interval, p->sample_time) / p->sample_time;
            s->since[i] = 0.0;
            double slip = (rw - v) / py_max(py_max(v, rw), p->low_speed);
            if (usable && !(h & F_NO_FIT) && (h & FXP_VALID))
                friction_sample(p, s, i, fabs(mu), fabs(slip), mu * slip > 0.0, w, interval,
                                sigma_s);
            s->last_slip[i] = fabs(slip);
            s->last_mu[i] = fabs(mu);
        }
        if (!usable || ((h & F_NO_FIT) && s->state[i] != MU_MEASURED)
            || s->since_fitted[i] > p->stale_time) {
            friction_unknown(s, i);
        } else if (!(h & F_NO_FIT) && sampled && s->since_judged[i] >= p->judge_every) {
            s->since_judged[i] = 0.0;
            friction_age(p, s, i);
            if (s->weight[i] == 0.0)
                friction_unknown(s, i); /* (nothing fitted: every curve fits) */
            else
                friction_judge(p, s, i);
        }
    }
}

static int friction_surface(const host_friction_params *p, double lo, double hi)
{ /* friction.surface_of: the bands' edges lowest first, ice (class 4) to dry (class 1) */
    for (int b = 0; b < 4; b++)
        if (p->edges[b] <= lo && hi < p->edges[b + 1]) return 4 - b;
    return 0;
}

/* friction.grip_of: wheel i's class (0 where UNKNOWN), and the car's, the highest of them */
static int friction_wheel_surface(const host_friction_params *p, const host_friction_state *s,
                                  int i)
{
    return s->state[i] != MU_UNKNOWN ? friction_surface(p, s->mu_lo[i], s->mu_hi[i]) : 0;
}

static int friction_car_surface(const host_friction_params *p, const host_friction_state *s)
{
    int car = 0;
    for (int i = 0; i < p->wheels; i++) {
        int c = friction_wheel_surface(p, s, i);
        car = c > car ? c : car;
    }
    return car;
}

/* FrictionEstimator.run_columns: a run's rows in one call; every output (wheels, n) but the
 * car's surface (n); the accelerometer's reading held from its last finite row. */
void host_friction_run(const host_friction_params *p, host_friction_state *s, int64_t n,
                       double t_prev, const double *t, const double *force,
                       const double *wheel_speed, const double *health, const double *v,
                       const double *accel, double *mu_used, double *mu_max, double *mu_lo,
                       double *mu_hi, double *state, double *surface, double *car_surface)
{
    double held = NAN, f[FXP_WHEELS], ws[FXP_WHEELS], h[FXP_WHEELS];
    for (int64_t k = 0; k < n; k++) {
        if (accel && isfinite(accel[k])) held = accel[k];
        for (int i = 0; i < p->wheels; i++) {
            f[i] = force[i * n + k];
            ws[i] = wheel_speed[i * n + k];
            h[i] = health[i * n + k];
        }
        double dt = isnan(t_prev) ? 0.0 : t[k] - t_prev;
        t_prev = t[k];
        host_friction_step(p, s, dt, f, ws, h, v[k], held);
        for (int i = 0; i < p->wheels; i++) {
            mu_used[i * n + k] = s->mu_used[i];
            mu_max[i * n + k] = s->mu_max[i];
            mu_lo[i * n + k] = s->mu_lo[i];
            mu_hi[i * n + k] = s->mu_hi[i];
            state[i * n + k] = (double)s->state[i];
            surface[i * n + k] = (double)friction_wheel_surface(p, s, i);
        }
        car_surface[k] = (double)friction_car_surface(p, s);
    }
}
