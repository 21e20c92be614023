/*
 * dob_fixed.h - saturating and rounding helpers for dobgen's fixed-point code.
 *
 * All helpers are static inline, use stdint types only, and never rely on
 * implementation-defined behaviour: right shifts are applied to non-negative
 * values only, and no signed overflow can occur for the documented ranges.
 */
#ifndef DOB_FIXED_H
#define DOB_FIXED_H

#include <stdint.h>

/*
 * dob_sat_q31 - saturate a 64-bit value to the int32 range.
 * Scaling: unchanged. Overflow: values outside [INT32_MIN, INT32_MAX] clamp.
 */
static inline int32_t dob_sat_q31(int64_t v)
{
    if (v > (int64_t)INT32_MAX) {
        return INT32_MAX;
    }
    if (v < (int64_t)INT32_MIN) {
        return INT32_MIN;
    }
    return (int32_t)v;
}

/*
 * dob_sat_q15 - saturate a 32-bit value to the int16 range.
 * Scaling: unchanged. Overflow: values outside [INT16_MIN, INT16_MAX] clamp.
 */
static inline int16_t dob_sat_q15(int32_t v)
{
    if (v > (int32_t)INT16_MAX) {
        return INT16_MAX;
    }
    if (v < (int32_t)INT16_MIN) {
        return INT16_MIN;
    }
    return (int16_t)v;
}

/*
 * dob_rshift_rnd_s64 - floor((v + 2^(s-1)) / 2^s): round to nearest, ties up.
 * Valid for 1 <= s <= 62 and |v| < 2^62 (then v + 2^(s-1) cannot overflow).
 * s <= 0 returns v unchanged. Negative values are handled without shifting a
 * negative number (which C leaves implementation-defined).
 */
static inline int64_t dob_rshift_rnd_s64(int64_t v, int s)
{
    int64_t t;
    if (s <= 0) {
        return v;
    }
    t = v + ((int64_t)1 << (s - 1));
    if (t >= 0) {
        return t >> s;
    }
    return -((-t + (((int64_t)1 << s) - 1)) >> s);
}

/*
 * dob_rshift_rnd_s32 - 32-bit twin of dob_rshift_rnd_s64.
 * Valid for 1 <= s <= 30 and |v| < 2^30.
 */
static inline int32_t dob_rshift_rnd_s32(int32_t v, int s)
{
    int32_t t;
    if (s <= 0) {
        return v;
    }
    t = v + ((int32_t)1 << (s - 1));
    if (t >= 0) {
        return t >> s;
    }
    return -((-t + (((int32_t)1 << s) - 1)) >> s);
}

/*
 * dob_sub_sat_q31 - a - b saturated to int32 (computed in 64 bits, no overflow).
 */
static inline int32_t dob_sub_sat_q31(int32_t a, int32_t b)
{
    return dob_sat_q31((int64_t)a - (int64_t)b);
}

/*
 * dob_sub_sat_q15 - a - b saturated to int16 (computed in 32 bits, no overflow).
 */
static inline int16_t dob_sub_sat_q15(int16_t a, int16_t b)
{
    return dob_sat_q15((int32_t)a - (int32_t)b);
}

/*
 * dob_mul_q31 - (a * b) in Q31, rounded to nearest, saturated.
 * The 64-bit product cannot overflow; only INT32_MIN * INT32_MIN saturates.
 */
static inline int32_t dob_mul_q31(int32_t a, int32_t b)
{
    return dob_sat_q31(dob_rshift_rnd_s64((int64_t)a * (int64_t)b, 31));
}

/*
 * dob_mul_q15 - (a * b) in Q15, rounded to nearest, saturated.
 * Only INT16_MIN * INT16_MIN saturates.
 */
static inline int16_t dob_mul_q15(int16_t a, int16_t b)
{
    return dob_sat_q15(dob_rshift_rnd_s32((int32_t)a * (int32_t)b, 15));
}

#endif /* DOB_FIXED_H */
