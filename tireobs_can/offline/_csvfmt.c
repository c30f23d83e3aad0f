/* CSV rows of float columns with fixed decimals: the estimate writer's formatter (columns.py
 * append_columns), loaded with ctypes; the numpy formatter there is its fallback and its
 * reference (the same characters: |x| 10^d rounded half to even, the digits, the sign of a
 * non-zero result, NaN and inf as an empty cell). */
#include <math.h>
#include <stdint.h>

static const double P10[] = {1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9};

/* data: ncol columns of n doubles, column after column; decimals[c] in 0..9; out: room for
 * n * ncol * 22 + n bytes (each |x| 10^d below 2^63: columns.py checks). Returns bytes written. */
int64_t csv_format(const double *data, int64_t ncol, int64_t n, const int32_t *decimals,
                   char *out)
{
    char *p = out;
    for (int64_t r = 0; r < n; r++) {
        for (int64_t c = 0; c < ncol; c++) {
            double x = data[c * n + r];
            if (c) *p++ = ',';
            if (!isfinite(x)) continue;
            int d = decimals[c];
            uint64_t v = (uint64_t)rint(fabs(x) * P10[d]);
            if (x < 0 && v) *p++ = '-';
            char tmp[24];
            int k = 0;
            do { tmp[k++] = (char)('0' + v % 10); v /= 10; } while (v);
            while (k <= d) tmp[k++] = '0';
            for (int j = k - 1; j >= d; j--) *p++ = tmp[j];
            if (d) {
                *p++ = '.';
                for (int j = d - 1; j >= 0; j--) *p++ = tmp[j];
            }
        }
        *p++ = '\n';
    }
    return (int64_t)(p - out);
}

#ifndef TIREOBS_SOURCE_HASH
#define TIREOBS_SOURCE_HASH "unknown"
#endif

/* the hash of this file, embedded at build time (tireobs_can/build_id.py) */
const char *tireobs_source_hash(void) { return TIREOBS_SOURCE_HASH; }
