/* The fixed-point step's arithmetic (fxp.c and fxp_ecu.c): saturating int32 operations on
 * int64 intermediates, inlined where they are used. Internal: not part of the kernel's calls. */
#ifndef TIREOBS_FXP_OPS_H
#define TIREOBS_FXP_OPS_H

#include "fxp.h"

#define I32_MAX 2147483647L
#define I32_MIN (-2147483647L - 1)
#define ONE_S FXP_ONE_S
#ifdef __GNUC__ /* flash: what runs once a window or a reset is not copied into every caller */
#define RARE __attribute__((cold, noinline))
#define OUTLINE __attribute__((noinline))
#define INLINE __attribute__((always_inline)) inline
#else
#define RARE
#define OUTLINE
#define INLINE inline
#endif

INLINE static int32_t sat32(int64_t x)
{ /* the common case, a value that fits, is one compare of the high word with the low's sign */
    int32_t lo = (int32_t)x;
    return (int64_t)lo == x ? lo : x < 0 ? (int32_t)I32_MIN : (int32_t)I32_MAX;
}
INLINE static int32_t clip(int64_t x, int64_t lo, int64_t hi) { return sat32(x < lo ? lo : x > hi ? hi : x); }
INLINE static int64_t max64(int64_t a, int64_t b) { return b > a ? b : a; }
INLINE static int64_t min64(int64_t a, int64_t b) { return b < a ? b : a; }
INLINE static int64_t abs64(int64_t a) { return a < 0 ? -a : a; }

INLINE static int32_t mul(int32_t a, int32_t b, int shift)
{ /* (a b) >> shift, rounded, saturated; int32 x int32 is one SMULL */
    return sat32(((int64_t)a * b + (1LL << (shift - 1))) >> shift);
}

INLINE static int32_t mul64(int64_t a, int32_t b, int shift)
{ /* mul for the one product of three (lambda3 s h): |a| < 2^46 */
    return sat32((a * b + (1LL << (shift - 1))) >> shift);
}

#endif
