/* GENERATED from tireobs_can/core/abi.py by `python -m tireobs_can.tools.codegen`:
 * do not edit. The host kernel's float boundary (_kernel.c).
 */
#ifndef TIREOBS_HOST_ABI_H
#define TIREOBS_HOST_ABI_H

#include "fxp_abi.h"

#define FXP_MAX_SPEED 150.0
#define FXP_TORQUE_MAX 100000.0

typedef struct {
    fxp_gains gains;
    fxp_fusion fusion;
    double radius;
    double low_speed;
    double max_step;
    double brake_gain;
} host_params;

typedef struct {
    fxp_state wheel[FXP_WHEELS];
    double t_rem;
} host_state;

typedef struct {
    double omega;
    double v;
    double force;
    double slip;
    double theta1;
    double theta2;
    double health;
} host_wheel_out;

typedef struct {
    double v;
    double v_valid;
    double wheels_used;
    host_wheel_out wheel[FXP_WHEELS];
} host_vehicle_out;

typedef struct {
    double mass;
    double drag;
    double rolling;
    double radius;
    double low_speed;
    double wn;
    double learn_time;
    double learn_window;
    double offset_sigma;
    double offset_max;
    double agree;
    double agree_rate;
    double retake_time;
    double quiet_accel;
    double steady;
    double steady_time;
    double jump;
    double rolling_slip;
    double dead_reckon_max;
    double stale;
    double balance_time;
    double balance_abs;
    double balance_rel;
    double balance_hold;
    double balance_clear;
    double balance_memory;
    double min_speed;
    double free_t;
    double free_tv;
    double free_time;
    double offset_prior;
    double learn_speed_error;
    double free_agree;
    double speed_bound;
} host_aid_params;

typedef struct {
    double a;
    double a_lp;
    double since;
    double v;
    double offset;
    double learnt;
    double integral;
    double s_t;
    double s_r;
    double s_rt;
    double s_tt;
    double s_rr;
    double offset_sigma;
    double dead_reckoned;
    double w_prev;
    double disagree_for;
    double lp_force;
    double lp_ma;
    double bad_for;
    double good_for;
    double since_bad;
    double v_free;
    double since_free;
    double latest_wheel_speed[FXP_WHEELS];
    double torque_lp[FXP_WHEELS];
    int64_t n_learnt;
    int32_t tracking;
    int32_t quiet_before;
    int32_t prev_valid;
    int32_t balance_ok;
    int32_t primed;
} host_aid_state;

/* every struct's size, in the table's order: the bindings check their layout */
#define HOST_ABI_SIZES {sizeof(fxp_gains), sizeof(fxp_state), sizeof(fxp_fusion), sizeof(fxp_ecu_gains), sizeof(fxp_ecu_out), sizeof(host_params), sizeof(host_state), sizeof(host_wheel_out), sizeof(host_vehicle_out), sizeof(host_aid_params), sizeof(host_aid_state)}

#endif
