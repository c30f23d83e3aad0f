/* The host's float helpers (the kernel's boundary, aid.c, torque_frames.c, the C tick):
 * Python's two-argument min and max, the first unless the second compares below (above) it,
 * so that a NaN goes where Python's does and the twins give the same bits. */
#ifndef TIREOBS_HOST_OPS_H
#define TIREOBS_HOST_OPS_H

static inline double py_min(double a, double b) { return b < a ? b : a; }
static inline double py_max(double a, double b) { return b > a ? b : a; }

#endif
