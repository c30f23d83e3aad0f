/* The fixed-point estimator's step in C99: integers only, no division, no allocation.
 *
 * One source for two builds: the host kernel (_smo.c, loaded with ctypes) and the MCU firmware
 * (firmware/, a Cortex-M4 without FPU use). observer_fixed.py, vehicle.py (fuse_speed_q) and
 * ecu.py are the reference; this is their line-by-line twin, bit for bit. docs/firmware.md says
 * how an ECU's 1 ms task calls it and the Q format of every value.
 */
#ifndef TIREOBS_FXP_H
#define TIREOBS_FXP_H

#include <stdint.h>

#define FXP_DESIGNS 64     /* observer.DESIGNS: gain designs for intervals of 1..64 steps */
#define FXP_WINDOW_CAP 256 /* observer.WINDOW_CAP */
#define FXP_STEP_CAP (1L << 30) /* observer_fixed.STEP_CAP */
#define FXP_WHEELS 4

/* Health bits (types.Health, the DBC's WheelHealth value table) */
enum { FXP_VALID = 1, FXP_STALE = 2, FXP_LOCKED = 4, FXP_STANDSTILL = 8, FXP_RESET = 16,
       FXP_SATURATED = 32, FXP_UNCONVERGED = 64, FXP_DEAD_RECKONED = 128 };
/* Input faults of ecu.py, per wheel, in fxp_ecu_out.faults */
enum { FXP_SPEED_INVALID = 1, FXP_SPEED_RANGE = 2, FXP_PRESSURE_FAULT = 4,
       FXP_TORQUE_FAULT = 8 };

/* observer_fixed.FixedGains in its field order (each value's Q format is named there) */
typedef struct {
    int32_t h_q24, k_tj, k_fj, k_fw, k_s[FXP_DESIGNS], k_w, r_q16, k_fm, k_cx;
    int32_t l2[3 * FXP_DESIGNS], l3[2 * FXP_DESIGNS], k_kappa, k_e3, k_q1, k_q2, k_hold;
    int32_t a_max, f_max, th1_lim, th2_min, th2_max, lock_w, standstill_v, low_v, deep_q16;
    int32_t free_f, free_t, w_max, stale_steps[FXP_DESIGNS], hold_steps[FXP_DESIGNS];
    int32_t divergence_steps, reset_steps, max_gap_steps, k_ir, k_fwr, k_jr, window_steps;
    int32_t f_tol, valid_v, valid_w, jump_w, jump_f, jump_t, jump_v, jump_a, jump_k, f_slew;
    int32_t th1_init, th2_init;
} fxp_gains;

/* One wheel's observer (FixedPointObserver's attributes): 8 int64 window sums, the rest int32 */
typedef struct {
    int64_t sf, sf2, sd, sd2;     /* the open consistency window's sums: Q4, Q8, Q4, Q8 x steps */
    int64_t psf, psf2, psd, psd2; /* the window that closed last (prev) */
    int32_t w, v, f, f_held, th1, th2, s, torque, since_meas, saturated_for, reset_for;
    int32_t y_last, y_win, win_n, unconverged_for, f_sample, prev_y, prev_n, v_init;
    int32_t iv1, iv2, ema8, design;
    int32_t initialised, locked, deep, has_last, has_win, converged, has_prev, too_slow;
    int32_t anchored, has_v_init;
} fxp_state;

/* vehicle.FixedFusion */
typedef struct { int32_t outlier_abs, outlier_rel, k_pull; } fxp_fusion;

/* ecu.EcuGains: the observer, the fusion and the DBC's raw encodings */
typedef struct {
    fxp_gains obs;
    fxp_fusion fusion;
    int32_t k_n;                            /* dt_us -> steps, shift 32 */
    int32_t k_ws, ws_max, ws_invalid;       /* wheel speed raw -> Q16 omega, shift 8 */
    int32_t k_bp, bp_max, bp_invalid;       /* brake pressure raw -> Q4 torque, shift 8 */
    int32_t k_dq, dq_max, dq_invalid;       /* drive torque raw -> Q4 torque, shift 8 */
    int32_t k_fo, force_max, force_invalid; /* Q4 force -> raw, shift 24 */
    int32_t k_vo, speed_max, speed_invalid; /* Q16 speed -> raw, shift 24 */
    int32_t k_so, slip_max, slip_invalid;   /* Q15 slip -> raw, shift 24 */
} fxp_ecu_gains;

/* One call's outputs as the raw integers of the TireForces, VehicleSpeedEst and
 * EstimatorStatus signals (the invalid raw value where the estimate is not VALID) */
typedef struct {
    int32_t force[FXP_WHEELS], slip[FXP_WHEELS], health[FXP_WHEELS], faults[FXP_WHEELS];
    int32_t speed, speed_valid, wheels_used;
} fxp_ecu_out;

int32_t fxp_ratio(int32_t a, int32_t d, int shift);
void fxp_learn_interval(int64_t steps, int32_t *iv1, int32_t *iv2, int32_t *ema8,
                        int32_t *design, int32_t *too_slow);

void fxp_init(const fxp_gains *g, fxp_state *o);
void fxp_step_n(const fxp_gains *g, fxp_state *o, int32_t n, int has_y, int32_t y,
                int32_t torque_q4);
int32_t fxp_health(const fxp_gains *g, const fxp_state *o);
int fxp_trusted(const fxp_gains *g, const fxp_state *o);
int32_t fxp_slip_q15(const fxp_gains *g, const fxp_state *o);
void fxp_fuse(const fxp_fusion *fu, fxp_state *wheels, const int trusted[FXP_WHEELS], int32_t n,
              int32_t *v, int32_t *used, int *valid);

void fxp_ecu_init(const fxp_ecu_gains *c, fxp_state wheels[FXP_WHEELS]);
void fxp_ecu_step(const fxp_ecu_gains *c, fxp_state wheels[FXP_WHEELS], uint32_t dt_us,
                  const int32_t wheel_speed[FXP_WHEELS], const int32_t brake_pressure[FXP_WHEELS],
                  const int32_t drive_torque[FXP_WHEELS], fxp_ecu_out *out);

#endif
