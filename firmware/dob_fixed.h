/*
 * dob_fixed.h - run-time helpers of dobgen's generated controllers (all formats).
 *
 * Everything here is static inline (no object file, no global symbol): any number of
 * generated controllers link into one image. Only stdint/stdbool types are used. No
 * signed value is ever shifted (MISRA C:2012 Rule 10.1): a signed accumulator is
 * mapped to an unsigned one by flipping its sign bit (acc + 2^63 as an unsigned
 * number), shifted logically, and mapped back; no signed overflow can occur for the
 * documented ranges.
 *
 * Cost at every optimization level: with GCC and Clang each helper is forced inline
 * (DOB_INLINE: always_inline), so -O2, -O3 and -Os execute the same straight-line code
 * (at -Os GCC would otherwise call the rounding helper out of line, nearly doubling the
 * instructions per step). Other compilers get plain static inline.
 *
 * The ACSL contracts (the comments beginning with an at sign) state each helper's range
 * and result; `dobgen prove` checks them and the absence of run-time errors with Frama-C.
 */
#ifndef DOB_FIXED_H
#define DOB_FIXED_H

#include <stdbool.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#if defined(__GNUC__)
#define DOB_ALIGNED(n) __attribute__((aligned(n)))
#define DOB_INLINE static inline __attribute__((always_inline))
#else
#define DOB_ALIGNED(n)
#define DOB_INLINE static inline
#endif

#define DOB_F32_MAX 3.40282347e+38f

/*
 * dob_sat_q31 - saturate a 64-bit value to the int32 range.
 * Scaling: unchanged. Overflow: values outside [INT32_MIN, INT32_MAX] clamp.
 */
DOB_INLINE int32_t dob_sat_q31(int64_t v)
{
    int32_t r;
    if (v > (int64_t)INT32_MAX) {
        r = INT32_MAX;
    } else if (v < (int64_t)INT32_MIN) {
        r = (int32_t)INT32_MIN;
    } else {
        r = (int32_t)v;
    }
    return r;
}

/*
 * dob_sat_q15 - saturate a 32-bit value to the int16 range.
 * Scaling: unchanged. Overflow: values outside [INT16_MIN, INT16_MAX] clamp.
 */
DOB_INLINE int16_t dob_sat_q15(int32_t v)
{
    int16_t r;
    if (v > (int32_t)INT16_MAX) {
        r = INT16_MAX;
    } else if (v < (int32_t)INT16_MIN) {
        r = INT16_MIN;
    } else {
        r = (int16_t)v;
    }
    return r;
}

/*
 * dob_rshift_rnd_s64 - floor((v + 2^(s-1)) / 2^s): round to nearest, ties up.
 * Valid for 1 <= s <= 62 and |v| < 2^62; s == 0 returns v unchanged.
 * Computed on u = v + 2^63 (the sign bit flipped; 0 <= u < 2^64) with logical shifts.
 */
DOB_INLINE int64_t dob_rshift_rnd_s64(int64_t v, uint32_t s)
{
    int64_t r = v;
    if (s != 0u) {
        const uint32_t sb = 63u - s;
        const uint32_t sh = s - 1u;
        const uint64_t bias = (uint64_t)1u << sb;                   /* 2^63 / 2^s */
        const uint64_t flipped = (uint64_t)v ^ ((uint64_t)1u << 63u);
        const uint64_t t = (flipped + ((uint64_t)1u << sh)) >> s;
        /* t - bias is the signed result; computed without converting a value >= 2^63 */
        if (t >= bias) {
            const uint64_t d = t - bias;
            r = (int64_t)d;
        } else {
            const uint64_t d = bias - t;
            r = -(int64_t)d;
        }
    }
    return r;
}

/*
 * dob_rshift_rnd_s32 - 32-bit twin of dob_rshift_rnd_s64: valid for 1 <= s <= 30, |v| < 2^30.
 */
DOB_INLINE int32_t dob_rshift_rnd_s32(int32_t v, uint32_t s)
{
    int32_t r = v;
    if (s != 0u) {
        const uint32_t sb = 31u - s;
        const uint32_t sh = s - 1u;
        const uint32_t bias = (uint32_t)1u << sb;
        const uint32_t flipped = (uint32_t)v ^ ((uint32_t)1u << 31u);
        const uint32_t t = (flipped + ((uint32_t)1u << sh)) >> s;
        if (t >= bias) {
            const uint32_t d = t - bias;
            r = (int32_t)d;
        } else {
            const uint32_t d = bias - t;
            r = -(int32_t)d;
        }
    }
    return r;
}

/*
 * dob_rnd_sat_q31 - a 64-bit accumulator to Q31: floor((acc + 2^(s-1)) / 2^s) (round to
 * nearest, ties up), saturated to the int32 range. Valid for 1 <= s <= 62 and any acc.
 * For s <= 32 the value is offset by 2^(s+31) (unsigned arithmetic modulo 2^64), so the
 * logically shifted result lies in [0, 2^32) exactly when it fits int32: one test of the
 * high word decides saturation, the sign of acc its direction. The sum wraps modulo 2^64
 * only for s == 32 and acc >= 2^63 - 2^31 (the rounded value 2^31 then saturates; tested
 * separately). The saturated value is selected, not branched to, so that GCC does not
 * duplicate the following rows for a constant saturated value: -O2 and -Os then execute
 * the same instructions. With a constant s (as the generated code passes it) this is a
 * handful of instructions.
 */
/*@ requires 1 <= s <= 62;
    ensures INT32_MIN <= \result <= INT32_MAX;
*/
DOB_INLINE int32_t dob_rnd_sat_q31(int64_t acc, uint32_t s)
{
    int32_t r;
    const uint32_t sh = s - 1u;
    const uint64_t half = (uint64_t)1u << sh;                   /* 2^(s-1) */
    const uint64_t ua = (uint64_t)acc;
    if (s <= 32u) {
        const uint32_t so = s + 31u;
        const uint64_t u = ua + half + ((uint64_t)1u << so);
        const uint64_t w = u >> s;
        const uint64_t sat = (uint64_t)2147483647u + (ua >> 63u);   /* 2^31 - 1 or 2^31 */
        const bool wrapped = (s == 32u) && (acc > (INT64_MAX - (int64_t)2147483648));
        const uint32_t hi = (uint32_t)(w >> 32u);
        const bool over = wrapped || (hi != 0u);
        const uint64_t v = over ? (sat ^ (uint64_t)0x80000000u) : w;
        const uint64_t lo = v & (uint64_t)0xFFFFFFFFu;
        r = (int32_t)((int64_t)lo - (int64_t)2147483648);
    } else {
        /* |result| <= 2^(63-s) <= 2^30: no saturation; acc + 2^(s-1) wraps only for
         * acc > INT64_MAX - 2^(s-1), whose rounded value is 2^(63-s) */
        const uint32_t sb = 63u - s;
        const uint64_t bias = (uint64_t)1u << sb;
        const uint64_t flipped = ua ^ ((uint64_t)1u << 63u);
        const uint64_t t = (flipped + half) >> s;
        const bool wrapped = acc > (INT64_MAX - (int64_t)half);
        r = wrapped ? (int32_t)bias : (int32_t)((int64_t)t - (int64_t)bias);
    }
    return r;
}

/*
 * Row accumulator of the generated Q31 code (dob_acc_q31_t) with dob_mac_q31 (acc + k * x)
 * and dob_rnd_sat_acc_q31 (dob_rnd_sat_q31 of the accumulated sum). On cores with a
 * 32x32->64 multiply-accumulate (Cortex-M3/M4/M7, x86) the accumulator is int64_t and a MAC
 * is one SMLAL-class instruction. ARMv6-M (Cortex-M0/M0+) has no such instruction: there the
 * accumulator is the two's complement image of the exact sum in uint64_t (arithmetic modulo
 * 2^64, exact because the row scaling keeps every partial sum inside the int64 range) and four
 * 16x16 products replace the __aeabi_lmul call a 64-bit product would make. Both give the
 * same bits.
 */
#if defined(__ARM_ARCH_6M__)
typedef uint64_t dob_acc_q31_t;

DOB_INLINE dob_acc_q31_t dob_mac_q31(dob_acc_q31_t acc, int32_t k, int32_t x)
{
    /* unsigned 32x32 -> 64 product from four 16x16 products, as two 32-bit words */
    const uint32_t ua = (uint32_t)k;
    const uint32_t ub = (uint32_t)x;
    const uint32_t al = ua & 0xFFFFu;
    const uint32_t ah = ua >> 16u;
    const uint32_t bl = ub & 0xFFFFu;
    const uint32_t bh = ub >> 16u;
    const uint32_t lh = al * bh;
    const uint32_t mid = lh + (ah * bl);                 /* a carry out of mid is worth 2^48 */
    const uint32_t ll = al * bl;
    const uint32_t lo = ll + (mid << 16u);
    uint32_t hi = (ah * bh) + (mid >> 16u) + ((mid < lh) ? 0x10000u : 0u) + ((lo < ll) ? 1u : 0u);
    if (k < 0) {
        hi -= ub;   /* signed correction, modulo 2^32 of the high word */
    }
    if (x < 0) {
        hi -= ua;
    }
    return acc + (((uint64_t)hi << 32u) | (uint64_t)lo);
}

/*@ requires 1 <= s <= 62;
    ensures INT32_MIN <= \result <= INT32_MAX;
*/
DOB_INLINE int32_t dob_rnd_sat_acc_q31(dob_acc_q31_t acc, uint32_t s)
{
    int32_t r;
    const uint64_t neg = acc >> 63u;   /* the sign of the signed sum acc stands for */
    const uint32_t sh = s - 1u;
    const uint64_t half = (uint64_t)1u << sh;
    if (s <= 32u) {
        const uint32_t so = s + 31u;
        const uint64_t u = acc + half + ((uint64_t)1u << so);
        const uint64_t w = u >> s;
        const uint64_t sat = (uint64_t)2147483647u + neg;
        const bool wrapped = (s == 32u) && (neg == 0u) && (acc >= (uint64_t)0x7FFFFFFF80000000u);
        const uint32_t hi = (uint32_t)(w >> 32u);
        const bool over = wrapped || (hi != 0u);
        const uint64_t v = over ? (sat ^ (uint64_t)0x80000000u) : w;
        const uint64_t lo = v & (uint64_t)0xFFFFFFFFu;
        r = (int32_t)((int64_t)lo - (int64_t)2147483648);
    } else {
        const uint32_t sb = 63u - s;
        const uint64_t bias = (uint64_t)1u << sb;
        const uint64_t flipped = acc ^ ((uint64_t)1u << 63u);
        const uint64_t t = (flipped + half) >> s;
        const uint64_t edge = (uint64_t)0x7FFFFFFFFFFFFFFFu - half;
        const bool wrapped = (neg == 0u) && (acc > edge);
        r = wrapped ? (int32_t)bias : (int32_t)((int64_t)t - (int64_t)bias);
    }
    return r;
}
#else
typedef int64_t dob_acc_q31_t;

/*@ requires INT64_MIN <= acc + (integer)k * x <= INT64_MAX;
*/
DOB_INLINE dob_acc_q31_t dob_mac_q31(dob_acc_q31_t acc, int32_t k, int32_t x)
{
    return acc + ((int64_t)k * (int64_t)x);
}

/*@ requires 1 <= s <= 62;
    ensures INT32_MIN <= \result <= INT32_MAX;
*/
DOB_INLINE int32_t dob_rnd_sat_acc_q31(dob_acc_q31_t acc, uint32_t s)
{
    return dob_rnd_sat_q31(acc, s);
}
#endif

/*
 * dob_mac_f32 - acc + k * x in float32, the product rounded before the sum (no FMA).
 * On Cortex-M with a single-precision FPU (M4F, M7, M33) it is one VMLA.F32, which rounds
 * the product and then the sum (the bits of a separate multiply and add), written as that
 * one instruction so that every optimization level executes the same code: left to itself,
 * GCC at -O2 splits each VMLA into VMUL + VADD, at -Os it does not (12 % more instructions
 * per step at -O2 on hdd_discrete float32 sos). Elsewhere (and for the analysis) it is the
 * plain C expression.
 */
#if defined(__GNUC__) && defined(__ARM_FP) && ((__ARM_FP & 4) != 0) && \
    defined(__ARM_ARCH_PROFILE) && (__ARM_ARCH_PROFILE == 'M') && !defined(__FRAMAC__)
DOB_INLINE float dob_mac_f32(float acc, float k, float x)
{
    float r = acc;
    __asm__("vmla.f32 %0, %1, %2" : "+t"(r) : "t"(k), "t"(x));
    return r;
}
#else
DOB_INLINE float dob_mac_f32(float acc, float k, float x)
{
    return acc + (k * x);
}
#endif

/*
 * dob_rnd_sat_q15 - a 32-bit accumulator to Q15: floor((acc + 2^(s-1)) / 2^s), saturated.
 * Valid for 1 <= s <= 30 and any acc; the same offset scheme as dob_rnd_sat_q31 (offset
 * 2^(s+15); the sum wraps modulo 2^32 only for s == 16 and acc >= 2^31 - 2^15). Here a
 * branch measures cheaper than the select of dob_rnd_sat_q31 at -O2 and -Os alike.
 */
/*@ requires 1 <= s <= 30;
    ensures INT16_MIN <= \result <= INT16_MAX;
*/
DOB_INLINE int16_t dob_rnd_sat_q15(int32_t acc, uint32_t s)
{
    int16_t r;
    const uint32_t sh = s - 1u;
    const uint32_t half = (uint32_t)1u << sh;
    const uint32_t ua = (uint32_t)acc;
    if (s <= 16u) {
        const uint32_t so = s + 15u;
        const uint32_t u = ua + half + ((uint32_t)1u << so);
        const uint32_t w = u >> s;
        const bool wrapped = (s == 16u) && (acc > (INT32_MAX - (int32_t)32768));
        if (wrapped || ((w >> 16u) != 0u)) {
            r = (acc < 0) ? (int16_t)INT16_MIN : (int16_t)INT16_MAX;
        } else {
            const uint32_t lo = w & 0xFFFFu;
            r = (int16_t)((int32_t)lo - (int32_t)32768);
        }
    } else {
        const uint32_t sb = 31u - s;
        const uint32_t bias = (uint32_t)1u << sb;
        const uint32_t flipped = ua ^ ((uint32_t)1u << 31u);
        const uint32_t t = (flipped + half) >> s;
        const bool wrapped = acc > (INT32_MAX - (int32_t)half);
        r = wrapped ? (int16_t)bias : (int16_t)((int32_t)t - (int32_t)bias);
    }
    return r;
}

/*
 * dob_sub_sat_q31 - a - b saturated to int32 (computed in 64 bits, no overflow).
 */
DOB_INLINE int32_t dob_sub_sat_q31(int32_t a, int32_t b)
{
    return dob_sat_q31((int64_t)a - (int64_t)b);
}

/*
 * dob_sub_sat_q15 - a - b saturated to int16 (computed in 32 bits, no overflow).
 */
DOB_INLINE int16_t dob_sub_sat_q15(int16_t a, int16_t b)
{
    return dob_sat_q15((int32_t)a - (int32_t)b);
}

/*
 * dob_mul_q31 - (a * b) in Q31, rounded to nearest, saturated.
 * The 64-bit product cannot overflow; only INT32_MIN * INT32_MIN saturates.
 */
DOB_INLINE int32_t dob_mul_q31(int32_t a, int32_t b)
{
    return dob_rnd_sat_q31((int64_t)a * (int64_t)b, 31u);
}

/*
 * dob_mul_q15 - (a * b) in Q15, rounded to nearest, saturated.
 * Only INT16_MIN * INT16_MIN saturates.
 */
DOB_INLINE int16_t dob_mul_q15(int16_t a, int16_t b)
{
    return dob_rnd_sat_q15((int32_t)a * (int32_t)b, 15u);
}

/*
 * dob_finite_f32 - true unless v is NaN or +-Inf (no <math.h> needed; relies on IEEE
 * comparisons, so do not build with -ffast-math / -ffinite-math-only). Comparisons only:
 * no arithmetic on a value that may not be finite.
 */
DOB_INLINE bool dob_finite_f32(float v)
{
    return (v >= -DOB_F32_MAX) && (v <= DOB_F32_MAX);
}

#ifdef __cplusplus
}
#endif

#endif /* DOB_FIXED_H */
