/* The ARMv6-M (Cortex-M0) branch of dob_fixed.h, compiled on the host: its 16x16-product
 * multiply-accumulate and unsigned-accumulator rounding against plain int64 arithmetic. */
#define __ARM_ARCH_6M__ 1
#include "dob_fixed.h"

long m0_mac_mismatches(void);

long m0_mac_mismatches(void)
{
    uint64_t st = 0x9E3779B97F4A7C15ull;
    long bad = 0;
    long i;
    for (i = 0; i < 2000000; i++) {
        int32_t k;
        int32_t x;
        int64_t exact;
        dob_acc_q31_t acc;
        uint32_t s;
        st ^= st << 13;
        st ^= st >> 7;
        st ^= st << 17;
        k = (int32_t)(uint32_t)(st >> 32);
        x = (int32_t)(uint32_t)st;
        if (i % 5 == 0) { k = INT32_MIN; }
        if (i % 7 == 0) { x = (i % 2) ? INT32_MIN : INT32_MAX; }
        exact = (int64_t)k * (int64_t)x;
        acc = dob_mac_q31(dob_mac_q31(0, k, x), (int32_t)(i % 1000) - 500, x);
        exact += (int64_t)((int32_t)(i % 1000) - 500) * (int64_t)x;
        if (acc != (uint64_t)exact) {
            bad++;
        }
        s = 1u + (uint32_t)(i % 40);
        if (dob_rnd_sat_acc_q31(acc, s) != dob_rnd_sat_q31(exact, s)) {
            bad++;
        }
        /* the whole int64 range and every shift 1..62, both ends included */
        exact = (int64_t)(st >> 1);
        if ((i % 3) == 0) {
            exact = -exact - 1;
        }
        if ((i % 5) == 1) {
            exact = INT64_MAX - (int64_t)(st % 4096u);
        }
        if ((i % 5) == 2) {
            exact = INT64_MIN + (int64_t)(st % 4096u);
        }
        s = 1u + (uint32_t)(i % 62);
        if (dob_rnd_sat_acc_q31((uint64_t)exact, s) != dob_rnd_sat_q31(exact, s)) {
            bad++;
        }
    }
    return bad;
}
