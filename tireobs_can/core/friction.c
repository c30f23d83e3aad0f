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

void host_friction_init(const host_friction_params *p, host_friction_state *s)
{
    for (int i = 0; i < FRICTION_SUMS; i++) s->sums[i] = 0.0;
    for (int i = 0; i < FXP_WHEELS; i++) {
        s->weight[i] = s->reached[i] = 0.0;
        s->mu_used[i] = s->mu_max[i] = s->mu_lo[i] = s->mu_hi[i] = NAN;
        s->state[i] = MU_UNKNOWN;
    }
    s->v_prev = NAN;
    s->a_est = 0.0;
    (void)p;
}

static double *friction_sums(const host_friction_params *p, host_friction_state *s, int i,
                             int which)
{
    (void)p;
    return s->sums + (i * 3 + which) * FRICTION_CURVES;
}

static void friction_forget(const host_friction_params *p, host_friction_state *s, int i)
{
    for (int j = 0; j < 3; j++) {
        double *sm = friction_sums(p, s, i, j);
        for (int k = 0; k < p->n_curves; k++) sm[k] = 0.0;
    }
    s->weight[i] = 0.0;
}

static void friction_unknown(host_friction_state *s, int i)
{
    s->state[i] = MU_UNKNOWN;
    s->mu_max[i] = s->mu_lo[i] = s->mu_hi[i] = NAN;
}

static void friction_sample(const host_friction_params *p, host_friction_state *s, int i,
                            double m, double sl, int same_sign, double w, double sigma_s)
{
    if (m < p->min_mu || !same_sign || sl >= p->slip_max) return;
    double x = sl / p->slip_step;
    int j = (int)x;
    j = j < p->n_slips - 2 ? j : p->n_slips - 2;
    double fr = x - (double)j;
    double *a = friction_sums(p, s, i, 0), *b = friction_sums(p, s, i, 1), *c = friction_sums(p, s, i, 2);
    for (int k = 0; k < p->n_curves; k++) {
        const double *mu = p->mu + k * p->n_slips;
        double f = mu[j] + fr * (mu[j + 1] - mu[j]);
        double g = p->slope[k * p->n_slips + j];
        double r = m - f;
        double wv = w / (p->sigma_mu * p->sigma_mu + (g * sigma_s) * (g * sigma_s));
        a[k] += wv * (r * r);
        b[k] += wv * (r * g);
        c[k] += wv * (g * g);
    }
    s->weight[i] += w;
    s->reached[i] = py_max(s->reached[i], m);
}

static void friction_judge(const host_friction_params *p, host_friction_state *s, int i)
{
    double *a = friction_sums(p, s, i, 0), *b = friction_sums(p, s, i, 1), *c = friction_sums(p, s, i, 2);
    double prior = 1.0 / (p->slip_offset * p->slip_offset);
    double score[FRICTION_CURVES];
    int best = 0;
    if (p->n_curves <= 0) {
        friction_unknown(s, i);
        return;
    }
    for (int k = 0; k < p->n_curves; k++) {
        score[k] = a[k] - b[k] * (b[k] / (c[k] + prior));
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
    double lo = py_max(p->d[first] - half, s->reached[i] - 2.0 * p->sigma_mu);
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
    double d_best = py_min(py_max(p->d[best], lo), hi);
    s->state[i] = hi - s->reached[i] <= p->peak_tol ? MU_MEASURED : MU_ESTIMATED;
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
                        const double *force, const double *slip, const double *health,
                        double v, double accel)
{
    double a = friction_accel(p, s, dt, v, accel);
    double transfer = -p->mass * a * p->cog_height / (2.0 * p->wheelbase);
    double decay = exp(-dt / p->fit_time);
    double w = dt / p->sample_time;
    double sigma_s = p->sigma_v / py_max(v, p->min_speed);
    for (int i = 0; i < p->wheels; i++) {
        double fz = p->normal_load + ((i < 2 || p->wheels == 1) ? transfer : -transfer);
        fz = py_max(fz, 0.1 * p->normal_load);
        double mu = force[i] / fz;
        s->mu_used[i] = mu;
        int h = (int)health[i];
        if (s->weight[i] > 0.0) {
            for (int j = 0; j < 3; j++) {
                double *sm = friction_sums(p, s, i, j);
                for (int k = 0; k < p->n_curves; k++) sm[k] *= decay;
            }
            s->weight[i] *= decay;
            if (s->weight[i] < p->forget_weight) friction_forget(p, s, i);
        }
        s->reached[i] = py_max(0.0, s->reached[i] - p->hold_decay * dt);
        int usable = !(h & F_NO_USE) && v >= p->min_speed && isfinite(mu);
        if (usable && !(h & F_NO_FIT) && (h & FXP_VALID))
            friction_sample(p, s, i, fabs(mu), fabs(slip[i]), mu * slip[i] > 0.0, w, sigma_s);
        if (!usable || ((h & F_NO_FIT) && s->state[i] != MU_MEASURED))
            friction_unknown(s, i);
        else if (!(h & F_NO_FIT) && s->weight[i] == 0.0)
            friction_unknown(s, i); /* (nothing fitted: every curve fits) */
        else if (!(h & F_NO_FIT))
            friction_judge(p, s, i);
    }
}

static int friction_surface(const host_friction_params *p, double lo, double hi)
{ /* friction.surface_of: the bands' edges lowest first, ice (class 4) to dry (class 1) */
    for (int b = 0; b < 4; b++)
        if (p->edges[b] <= lo && hi < p->edges[b + 1]) return 4 - b;
    return 0;
}

/* FrictionEstimator.run_columns: a run's rows in one call; every output (wheels, n) but the
 * car's surface (n); the accelerometer's reading held from its last finite row. */
void host_friction_run(const host_friction_params *p, host_friction_state *s, int64_t n,
                       double t_prev, const double *t, const double *force, const double *slip,
                       const double *health, const double *v, const double *accel,
                       double *mu_used, double *mu_max, double *mu_lo, double *mu_hi,
                       double *state, double *surface, double *car_surface)
{
    double held = NAN, f[FXP_WHEELS], sl[FXP_WHEELS], h[FXP_WHEELS];
    for (int64_t k = 0; k < n; k++) {
        if (accel && isfinite(accel[k])) held = accel[k];
        for (int i = 0; i < p->wheels; i++) {
            f[i] = force[i * n + k];
            sl[i] = slip[i * n + k];
            h[i] = health[i * n + k];
        }
        double dt = isnan(t_prev) ? 0.0 : t[k] - t_prev;
        t_prev = t[k];
        host_friction_step(p, s, dt, f, sl, h, v[k], held);
        int car = 0;
        for (int i = 0; i < p->wheels; i++) {
            mu_used[i * n + k] = s->mu_used[i];
            mu_max[i * n + k] = s->mu_max[i];
            mu_lo[i * n + k] = s->mu_lo[i];
            mu_hi[i * n + k] = s->mu_hi[i];
            state[i * n + k] = (double)s->state[i];
            int c = s->state[i] != MU_UNKNOWN ? friction_surface(p, s->mu_lo[i], s->mu_hi[i]) : 0;
            surface[i * n + k] = (double)c;
            car = c > car ? c : car;
        }
        car_surface[k] = (double)car;
    }
}
