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

/* every struct's size, in the table's order: the bindings check their layout */
#define HOST_ABI_SIZES {sizeof(fxp_gains), sizeof(fxp_state), sizeof(fxp_fusion), sizeof(fxp_ecu_gains), sizeof(fxp_ecu_out), sizeof(host_params), sizeof(host_state), sizeof(host_wheel_out), sizeof(host_vehicle_out)}

#endif
