/* The host kernel: fxp.c, the one compiled observer, behind a float boundary (loaded with
 * ctypes by kernel.py; no Python API, no allocation, no globals). The daemon's 1 kHz tick and
 * the offline replay call it; the MCU firmware builds the same fxp.c behind its raw one.
 *
 * Floats in (rad/s, bar, N m, s), integers through fxp_step_n, floats out. The time between
 * calls counts in whole nominal steps; what is left over carries to the next call (t_rem), so
 * inputs at any rate are integrated for their whole time.
 */
#include <math.h>
#include <stdint.h>

#include "host_abi.h"
#include "host_ops.h"

#include "fxp.c" /* one translation unit: the compiler inlines across them */
#include "fxp_ecu.c"
#include "aid.c" /* the accelerometer aid (acceleration.py's twin) */
#include "torque_frames.c" /* D30 (torque_frames.py's twin) */
#include "friction.c" /* the road's grip (friction.py's twin) */

#ifndef TIREOBS_SOURCE_HASH
#define TIREOBS_SOURCE_HASH "unknown"
#endif


static int32_t qf(double x, int frac)
{ /* fixed.q: float to saturated fixed point; rint is Python's round (ties to even) */
    if (!isfinite(x)) return 0;
    x = x * (double)(1LL << frac);
    x = x < 2147483647.0 ? x : 2147483647.0;
    x = x > -2147483648.0 ? x : -2147483648.0;
    return (int32_t)rint(x);
}

static int32_t host_steps(const host_params *p, host_state *st, double dt)
{ /* whole nominal steps of dt and the time left over before it */
    if (!(dt > 0.0) || !isfinite(dt)) return 0;
    double t = dt + st->t_rem, n = rint(py_min(t / p->max_step, 1e15));
    if (n >= (double)FXP_STEP_CAP) { /* beyond any gap: the observers restart alike */
        st->t_rem = 0.0;
        return (int32_t)FXP_STEP_CAP;
    }
    st->t_rem = t - n * p->max_step;
    return (int32_t)n;
}

static void wheel_estimate(const host_params *p, const fxp_state *o, host_wheel_out *e)
{
    double w = o->w / 65536.0, v = py_min(o->v / 65536.0, FXP_MAX_SPEED), rw = p->radius * w;
    e->omega = w; e->v = v; e->force = o->f / 16.0;
    e->slip = (rw - v) / py_max(py_max(v, rw), p->low_speed);
    e->theta1 = o->th1 / 16.0; e->theta2 = o->th2 / 65536.0;
    e->health = fxp_health(&p->gains, o);
}

static int wheel_step(const host_params *p, fxp_state *o, int32_t n, double wheel_speed,
                      double torque, double unseen, host_wheel_out *e)
{ /* one wheel: a lost sample is NaN, an unknown torque keeps the last; unseen (N m) the
   * torque's possible move since its frames (D30), not positive or NaN: none; returns
   * trusted */
    int has_y = isfinite(wheel_speed);
    int32_t t_q = isfinite(torque)
        ? qf(py_max(py_min(torque, FXP_TORQUE_MAX), -FXP_TORQUE_MAX), 4) : o->torque;
    int32_t u_q = unseen > 0.0 ? qf(py_min(unseen, FXP_TORQUE_MAX), 4) : 0;
    fxp_step_n(&p->gains, o, n, has_y, has_y ? qf(wheel_speed, 16) : 0, t_q, u_q);
    wheel_estimate(p, o, e);
    return fxp_trusted(&p->gains, o);
}

void host_init(const host_params *p, host_state *st)
{
    for (int i = 0; i < FXP_WHEELS; i++) fxp_init(&p->gains, &st->wheel[i]);
    st->t_rem = 0.0;
}

/* One tick of the car: T = drive torque - brake gain x pressure per wheel, then the fusion. */
void host_vehicle_step(const host_params *p, host_state *st, double dt,
                       const double *wheel_speed, const double *brake_pressure,
                       const double *drive_torque, const double *unseen,
                       host_vehicle_out *out)
{
    int trusted[FXP_WHEELS];
    int32_t n = host_steps(p, st, dt), v, used;
    int valid;
    for (int i = 0; i < FXP_WHEELS; i++) {
        double bp = isfinite(brake_pressure[i]) ? brake_pressure[i] : 0.0;
        host_wheel_out *e = &out->wheel[i];
        trusted[i] = wheel_step(p, &st->wheel[i], n, wheel_speed[i],
                                drive_torque[i] - p->brake_gain * py_max(bp, 0.0),
                                unseen ? unseen[i] : 0.0, e)
                     && ((int)e->health & (FXP_VALID | FXP_STANDSTILL));
    }
    fxp_fuse(&p->fusion, st->wheel, trusted, n, &v, &used, &valid);
    out->v = v / 65536.0;
    out->wheels_used = used;
    out->v_valid = valid;
    if (!valid) /* no wheel supports the speed: every wheel's slip is dead-reckoned */
        for (int i = 0; i < FXP_WHEELS; i++)
            out->wheel[i].health = (double)(((int)out->wheel[i].health & ~FXP_VALID)
                                            | FXP_DEAD_RECKONED);
}

/* A recorded run: ``n`` rows of ``nw`` (1 or 4) wheels, row-major per wheel (omega[i n + k]),
 * outputs likewise. One wheel has no fusion partner: its own speed is the vehicle speed.
 * ``t_prev`` is the time of the row before the first (a run fed in chunks), NaN for none. */
void host_vehicle_run(const host_params *p, host_state *st, int64_t nw, int64_t n,
                      double t_prev, const double *t, const double *omega,
                      const double *torque, const double *unseen, double *v_hat,
                      double *f_hat, double *v_wheel, double *slip, int64_t *health)
{ /* (unseen: as torque, or NULL for none) */
    static const double zero[FXP_WHEELS] = {0.0, 0.0, 0.0, 0.0};
    double ws[FXP_WHEELS], tq[FXP_WHEELS], un[FXP_WHEELS];
    double prev = isfinite(t_prev) ? t_prev : n > 0 ? t[0] : 0.0;
    host_vehicle_out out;
    for (int64_t k = 0; k < n; k++) {
        double dt = t[k] - prev;
        prev = t[k];
        if (nw == 1) {
            host_wheel_out *e = &out.wheel[0];
            if (!wheel_step(p, &st->wheel[0], host_steps(p, st, dt), omega[k], torque[k],
                            unseen ? unseen[k] : 0.0, e))
                e->health = (double)((int)e->health & ~FXP_VALID); /* each reason has a bit */
            out.v = e->v;
        } else {
            for (int i = 0; i < FXP_WHEELS; i++) {
                ws[i] = omega[i * n + k]; tq[i] = torque[i * n + k];
                un[i] = unseen ? unseen[i * n + k] : 0.0;
            }
            host_vehicle_step(p, st, dt, ws, zero, tq, un, &out);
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

/* What the bindings check at load: each struct's size (abi.STRUCTS' order) and the hash of
 * the sources this library was compiled from. */
int64_t host_sizeof(int which)
{
    static const int64_t sizes[] = HOST_ABI_SIZES;
    return which >= 0 && which < (int)(sizeof sizes / sizeof sizes[0]) ? sizes[which] : -1;
}

const char *tireobs_source_hash(void) { return TIREOBS_SOURCE_HASH; }
