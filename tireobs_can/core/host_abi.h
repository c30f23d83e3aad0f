/* GENERATED from tireobs_can/core/abi.py by `python -m tireobs_can.tools.codegen`:
 * do not edit. The host kernel's float boundary (_kernel.c).
 */
#ifndef TIREOBS_HOST_ABI_H
#define TIREOBS_HOST_ABI_H

#include "fxp_abi.h"

#define FXP_MAX_SPEED 150.0
#define FXP_TORQUE_MAX 100000.0
#define TICK_SIGNALS 8L
#define TICK_INPUTS 4L
#define TICK_OUTPUTS 7L
#define TICK_REJECTS 5L
#define TICK_CALIBRATION 256L
#define TICK_BATCH 64L
#define TICK_RING 64L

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

typedef struct {
    double normal_load;
    double mass;
    double cog_height;
    double wheelbase;
    double min_speed;
    double d_min;
    double d_max;
    double d_step;
    double slip_max;
    double slip_step;
    double min_mu;
    double sigma_mu;
    double sigma_v;
    double sigma_v_unmeasured;
    double free_mu;
    double radius;
    double low_speed;
    double fit_time;
    double judge_every;
    double take_every;
    double stale_time;
    double sample_time;
    double slip_offset;
    double force_offset;
    double chi2;
    double misfit;
    double recent_time;
    double recent_misfit;
    double forget_weight;
    double min_weight;
    double width_max;
    double peak_tol;
    double peak_fraction;
    double hold_decay;
    double measured_time;
    double accel_time;
    double d[FRICTION_CURVES];
    double peak_slip[FRICTION_CURVES];
    double mu[FRICTION_TABLE];
    double slope[FRICTION_TABLE];
    double edges[5];
    int32_t n_curves;
    int32_t n_slips;
    int32_t wheels;
} host_friction_params;

typedef struct {
    double sums[FRICTION_SUMS];
    double weight[FXP_WHEELS];
    double reached[FXP_WHEELS];
    double since[FXP_WHEELS];
    double reached_slip[FXP_WHEELS];
    double pending[FXP_WHEELS];
    double since_judged[FXP_WHEELS];
    double since_fitted[FXP_WHEELS];
    double last_slip[FXP_WHEELS];
    double last_mu[FXP_WHEELS];
    double mu_used[FXP_WHEELS];
    double mu_max[FXP_WHEELS];
    double mu_lo[FXP_WHEELS];
    double mu_hi[FXP_WHEELS];
    double recent_z[FXP_WHEELS];
    double recent_w[FXP_WHEELS];
    double since_peak[FXP_WHEELS];
    int32_t state[FXP_WHEELS];
    int32_t best[FXP_WHEELS];
    double v_prev;
    double a_est;
} host_friction_state;

typedef struct {
    double last[8];
    double age[8];
    double rate[8];
    double slope[8];
    double unseen[FXP_WHEELS];
    double dt;
    double decay;
} host_torque_frames;

typedef struct {
    int32_t shift;
    int32_t bits;
    int32_t is_signed;
    int32_t has_invalid;
    int64_t invalid_raw;
    double scale;
    double offset;
    double lo;
    double hi;
    double tol;
} tick_signal;

typedef struct {
    int32_t frame_id;
    int32_t length;
    int32_t n_signals;
    int32_t data_ids[16];
    tick_signal signal[TICK_SIGNALS];
    double cycle_time;
} tick_message;

typedef struct {
    double stamp;
    int32_t frame_id;
    int32_t flags;
    int32_t length;
    uint8_t data[8];
} tick_frame;

typedef struct {
    double received_at;
    double budget;
    double dbc_budget;
    double rate_last;
    double rate_recent[3];
    double rate_interval;
    double cm_last_time;
    double cm_interval;
    double cm_timeout;
    int64_t cm_lost;
    int64_t accepted;
    int32_t cm_last;
    int32_t cm_candidate;
    int32_t cm_candidate_run;
    int32_t optional;
} tick_input;

typedef struct {
    double dt;
    double a;
    double v;
    double usable;
    double wheel_speed;
    double drive;
    double brake;
    double torque_known;
} tick_calibration;

typedef struct {
    double period;
    double spin;
    double deadline;
    double last_tick;
    double shifted;
    double margin;
    double target;
    double jitter;
    double mean;
    int64_t ticks;
    int64_t missed;
    int64_t frames;
    double lateness[TICK_RING];
    double latency[TICK_RING];
    int32_t phase_lock;
    int32_t n_lateness;
    int32_t n_latency;
} tick_clock;

typedef struct {
    host_params kernel;
    host_aid_params aid;
    host_friction_params grip;
    tick_message input[TICK_INPUTS];
    tick_message output[TICK_OUTPUTS];
    int32_t every[TICK_OUTPUTS];
    int32_t phase[TICK_OUTPUTS];
    int32_t has_aid;
    int32_t has_grip;
    int32_t frame_format;
    int32_t gaps_on_stamps;
    int32_t transmit;
    int32_t unusable;
    double brake_gain;
} tick_params;

typedef struct {
    host_state kernel;
    host_aid_state aid;
    host_friction_state grip;
    tick_input input[TICK_INPUTS];
    double wheel_speed[FXP_WHEELS];
    double brake_pressure[FXP_WHEELS];
    double drive_torque[FXP_WHEELS];
    host_torque_frames torque_frames;
    double acceleration;
    double wheel_speed_time;
    double wheel_speed_stamp;
    double latency;
    host_vehicle_out est;
    int64_t rejected[TICK_REJECTS];
    int64_t superseded;
    int64_t tx_errors;
    int64_t withheld;
    int64_t last_slot;
    int64_t frames_read;
    int64_t sent[TICK_OUTPUTS];
    int32_t counter[TICK_OUTPUTS];
    int32_t health[FXP_WHEELS];
    int32_t new_wheel_speed;
    int32_t new_brake;
    int32_t new_drive;
    int32_t got_wheel_speed;
    int32_t torque_ok;
    int32_t speed_valid;
    int32_t mode;
    int32_t diag_due;
    int32_t n_calibration;
    tick_calibration calibration[TICK_CALIBRATION];
} tick_state;

/* every struct's size, in the table's order: the bindings check their layout */
#define HOST_ABI_SIZES {sizeof(fxp_gains), sizeof(fxp_state), sizeof(fxp_fusion), sizeof(fxp_ecu_gains), sizeof(fxp_ecu_out), sizeof(host_params), sizeof(host_state), sizeof(host_wheel_out), sizeof(host_vehicle_out), sizeof(host_aid_params), sizeof(host_aid_state), sizeof(host_friction_params), sizeof(host_friction_state), sizeof(host_torque_frames), sizeof(tick_signal), sizeof(tick_message), sizeof(tick_frame), sizeof(tick_input), sizeof(tick_calibration), sizeof(tick_clock), sizeof(tick_params), sizeof(tick_state)}

#endif
