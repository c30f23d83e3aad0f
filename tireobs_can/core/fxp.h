/* The fixed-point estimator's step in C99: integers only, no division, no allocation.
 *
 * The one compiled observer: the host kernel (_kernel.c: the daemon and the replay, loaded with
 * ctypes) and the MCU firmware (firmware/, a Cortex-M4 without FPU use) build this source.
 * observer.py is the float reference it is tested against; fxp_abi.h, generated from
 * core/abi.py, holds its structs, constants and bits. docs/firmware.md says how an ECU's 1 ms
 * task calls it and the Q format of every value (core/fixed.py).
 */
#ifndef TIREOBS_FXP_H
#define TIREOBS_FXP_H

#include <stdint.h>

#include "fxp_abi.h"

int32_t fxp_ratio(int32_t a, int32_t d, int shift);
void fxp_learn_interval(int64_t steps, int32_t *iv1, int32_t *iv2, int32_t *ema8,
                        int32_t *design, int32_t *too_slow);

void fxp_init(const fxp_gains *g, fxp_state *o);
void fxp_step_n(const fxp_gains *g, fxp_state *o, int32_t n, int has_y, int32_t y,
                int32_t torque_q4, int32_t unseen_q4);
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
