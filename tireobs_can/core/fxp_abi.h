/* GENERATED from tireobs_can/core/abi.py by `python -m tireobs_can.tools.codegen`:
 * do not edit. The kernel's structs, constants and bits.
 */
#ifndef TIREOBS_FXP_ABI_H
#define TIREOBS_FXP_ABI_H

#include <stdint.h>

#define FXP_WHEELS 4L
#define FXP_DESIGNS 64L
#define FXP_WINDOW_CAP 256L
#define FXP_STEP_CAP 1073741824L
#define FXP_LEARN_CAP 4194304L
#define FXP_ONE_S 32768L
#define FXP_RECIP_C1 1515870810L
#define FXP_RECIP_C2 1010580540L
#define FRICTION_CURVES 64L
#define FRICTION_SLIPS 128L
#define FRICTION_TABLE 8192L
#define FRICTION_SUMS 1536L

enum {
    FXP_VALID = 1,
    FXP_STALE = 2,
    FXP_LOCKED = 4,
    FXP_STANDSTILL = 8,
    FXP_RESET = 16,
    FXP_SATURATED = 32,
    FXP_UNCONVERGED = 64,
    FXP_DEAD_RECKONED = 128,
};

enum {
    FXP_NOT_VALID = 126,
};

enum {
    FXP_FAULT_SPEED_INVALID = 1,
    FXP_FAULT_SPEED_RANGE = 2,
    FXP_FAULT_PRESSURE = 4,
    FXP_FAULT_TORQUE = 8,
};

typedef struct {
    int32_t h_q24;
    int32_t k_tj;
    int32_t k_fj;
    int32_t k_fw;
    int32_t k_s[FXP_DESIGNS];
    int32_t k_w;
    int32_t r_q16;
    int32_t k_fm;
    int32_t k_cx;
    int32_t l2[3 * FXP_DESIGNS];
    int32_t l3[2 * FXP_DESIGNS];
    int32_t k_kappa;
    int32_t k_e3;
    int32_t k_q1;
    int32_t k_q2;
    int32_t k_hold;
    int32_t k_free;
    int32_t k_free_v;
    int32_t a_max;
    int32_t f_max;
    int32_t th1_lim;
    int32_t th2_min;
    int32_t th2_max;
    int32_t lock_w;
    int32_t standstill_v;
    int32_t low_v;
    int32_t deep_q16;
    int32_t free_f;
    int32_t free_t;
    int32_t free_tv;
    int32_t w_max;
    int32_t stale_steps[FXP_DESIGNS];
    int32_t hold_steps[FXP_DESIGNS];
    int32_t k_recip[FXP_DESIGNS];
    int32_t divergence_steps;
    int32_t reset_steps;
    int32_t max_gap_steps;
    int32_t k_ir;
    int32_t k_fwr;
    int32_t k_jr;
    int32_t window_steps;
    int32_t f_tol;
    int32_t valid_v;
    int32_t valid_w;
    int32_t jump_w;
    int32_t jump_f;
    int32_t jump_t;
    int32_t jump_v;
    int32_t jump_a;
    int32_t jump_k;
    int32_t f_slew;
    int32_t k_ju;
    int32_t m_unc;
    int32_t v_dispute;
    int32_t v_dispute_max;
    int32_t v_cap;
    int32_t th1_init;
    int32_t th2_init;
    int32_t slip_kappa;
    int32_t slip_kk;
    int32_t slip_learn;
    int32_t slip_floor;
} fxp_gains;

typedef struct {
    int64_t sf;
    int64_t sf2;
    int64_t sd;
    int64_t sd2;
    int64_t psf;
    int64_t psf2;
    int64_t psd;
    int64_t psd2;
    int32_t w;
    int32_t v;
    int32_t f;
    int32_t f_held;
    int32_t th1;
    int32_t th2;
    int32_t s;
    int32_t torque;
    int32_t since_meas;
    int32_t saturated_for;
    int32_t reset_for;
    int32_t y_last;
    int32_t y_win;
    int32_t win_n;
    int32_t unconverged_for;
    int32_t f_sample;
    int32_t prev_y;
    int32_t prev_n;
    int32_t v_init;
    int32_t iv1;
    int32_t iv2;
    int32_t ema8;
    int32_t design;
    int32_t initialised;
    int32_t locked;
    int32_t deep;
    int32_t has_last;
    int32_t has_win;
    int32_t converged;
    int32_t has_prev;
    int32_t too_slow;
    int32_t anchored;
    int32_t has_v_init;
    int32_t sq;
    int32_t sq_sample;
    int32_t t_sample;
    int32_t dy_sample;
    int32_t eq_last;
    int32_t eq_steps;
    int32_t moving;
    int32_t failed;
    int32_t v_anchor;
    int32_t v_dyn;
    int32_t v_abs;
    int32_t car;
    int32_t f_car;
    int32_t ramp_ok;
    int32_t ramp_from;
    int32_t ew;
    int32_t ef;
    int32_t cw;
    int32_t cf;
    int32_t ea;
    int32_t t_free;
    int32_t free;
    int32_t slip_last;
    int32_t slip_dev;
    int32_t has_slip;
    int32_t steady_last;
} fxp_state;

typedef struct {
    int32_t outlier_abs;
    int32_t outlier_rel;
    int32_t k_pull;
} fxp_fusion;

typedef struct {
    fxp_gains obs;
    fxp_fusion fusion;
    int32_t k_n;
    int32_t k_ws;
    int32_t ws_max;
    int32_t ws_invalid;
    int32_t k_bp;
    int32_t bp_max;
    int32_t bp_invalid;
    int32_t k_dq;
    int32_t dq_max;
    int32_t dq_invalid;
    int32_t k_fo;
    int32_t force_max;
    int32_t force_invalid;
    int32_t k_vo;
    int32_t speed_max;
    int32_t speed_invalid;
    int32_t k_so;
    int32_t slip_max;
    int32_t slip_invalid;
} fxp_ecu_gains;

typedef struct {
    int32_t force[FXP_WHEELS];
    int32_t slip[FXP_WHEELS];
    int32_t health[FXP_WHEELS];
    int32_t faults[FXP_WHEELS];
    int32_t speed;
    int32_t speed_valid;
    int32_t wheels_used;
} fxp_ecu_out;

#endif
