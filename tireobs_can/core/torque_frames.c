/* D30's torque frames compiled: core/torque_frames.py's TorqueFrames with two sources (brake,
 * drive) and four wheels, operation for operation (the same bits: tests/core/
 * test_torque_frames.py). Included by _kernel.c; the replay and the C tick run it. */
#include <math.h>
#include <stdint.h>

#include "host_abi.h"
#include "host_ops.h"

#define TF_DECAY_TIME 0.25 /* torque_frames.py's DECAY_TIME, MIN_GAP, SLOPE_TIME, LAG_TIME */
#define TF_MIN_GAP 1e-3
#define TF_SLOPE_TIME 0.005
#define TF_LAG_TIME 0.008

void host_torque_frames_init(host_torque_frames *tf)
{
    for (int k = 0; k < 2 * FXP_WHEELS; k++) {
        tf->last[k] = NAN;
        tf->age[k] = tf->rate[k] = tf->slope[k] = 0.0;
    }
    for (int w = 0; w < FXP_WHEELS; w++) tf->unseen[w] = 0.0;
    tf->dt = 0.0;
    tf->decay = 1.0;
}

/* TorqueFrames.step: frames[source * 4 + wheel] (N m, NaN: none this tick) */
void host_torque_frames_step(host_torque_frames *tf, double dt, const double *frames)
{
    dt = dt > 0.0 && isfinite(dt) ? dt : 0.0;
    if (dt != tf->dt) {
        tf->dt = dt;
        tf->decay = exp(-dt / TF_DECAY_TIME);
    }
    for (int w = 0; w < FXP_WHEELS; w++) tf->unseen[w] = 0.0;
    for (int k = 0; k < 2 * FXP_WHEELS; k++) {
        double x = frames[k], a = tf->age[k] + dt, r = tf->rate[k] * tf->decay;
        if (isfinite(x)) {
            if (isfinite(tf->last[k])) {
                double gap = py_max(a, TF_MIN_GAP), moved = (x - tf->last[k]) / gap;
                r = moved != 0.0 ? py_max(r, fabs(moved)) : 0.0; /* (unchanged: a plateau) */
                tf->slope[k] += py_min(1.0, gap / TF_SLOPE_TIME) * (moved - tf->slope[k]);
            }
            tf->last[k] = x;
            a = 0.0;
        }
        tf->age[k] = a;
        tf->rate[k] = r;
        tf->unseen[k % FXP_WHEELS] += r * a + fabs(tf->slope[k]) * TF_LAG_TIME;
    }
}

/* StreamEstimator._unseen: a run's rows, brake and drive (4, n) row-major per wheel, into
 * unseen (4, n); t_prev the time of the row before the first (NaN: none) */
void host_torque_frames_run(host_torque_frames *tf, int64_t n, double t_prev, const double *t,
                            const double *brake, const double *drive, double *unseen)
{
    double prev = isfinite(t_prev) ? t_prev : n > 0 ? t[0] : 0.0, frames[2 * FXP_WHEELS];
    for (int64_t k = 0; k < n; k++) {
        for (int w = 0; w < FXP_WHEELS; w++) {
            frames[w] = brake[w * n + k];
            frames[FXP_WHEELS + w] = drive[w * n + k];
        }
        host_torque_frames_step(tf, t[k] - prev, frames);
        prev = t[k];
        for (int w = 0; w < FXP_WHEELS; w++) unseen[w * n + k] = tf->unseen[w];
    }
}
