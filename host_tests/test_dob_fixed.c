/* Unity tests of the hand-written runtime: helpers at their edges and the row kernels. */
#include <stdint.h>
#include "unity.h"
#include "dob_fixed.h"
#include "dob_rows.h"

void setUp(void) {}
void tearDown(void) {}

static void test_sat_q31_edges(void)
{
    TEST_ASSERT_TRUE(dob_sat_q31((int64_t)INT32_MAX + 1) == INT32_MAX);
    TEST_ASSERT_TRUE(dob_sat_q31((int64_t)INT32_MIN - 1) == INT32_MIN);
    TEST_ASSERT_TRUE(dob_sat_q31(INT64_MAX) == INT32_MAX);
    TEST_ASSERT_TRUE(dob_sat_q31(INT64_MIN) == INT32_MIN);
    TEST_ASSERT_TRUE(dob_sat_q31(INT32_MIN) == INT32_MIN);
    TEST_ASSERT_TRUE(dob_sat_q31(-5) == -5);
}

static void test_sat_q15_edges(void)
{
    TEST_ASSERT_EQUAL_INT(INT16_MAX, dob_sat_q15(40000));
    TEST_ASSERT_EQUAL_INT(INT16_MIN, dob_sat_q15(-40000));
    TEST_ASSERT_EQUAL_INT(INT16_MIN, dob_sat_q15(INT16_MIN));
    TEST_ASSERT_EQUAL_INT(INT16_MAX, dob_sat_q15(INT16_MAX));
}

static void test_rounding_shift_ties_up_including_negatives(void)
{
    /* floor(v / 2 + 1/2) */
    TEST_ASSERT_TRUE(dob_rshift_rnd_s64(3, 1) == 2);    /* 1.5 -> 2 */
    TEST_ASSERT_TRUE(dob_rshift_rnd_s64(-3, 1) == -1);  /* -1.5 -> -1 */
    TEST_ASSERT_TRUE(dob_rshift_rnd_s64(-5, 1) == -2);  /* -2.5 -> -2 */
    TEST_ASSERT_TRUE(dob_rshift_rnd_s64(-7, 2) == -2);  /* -1.75 -> -2 */
    TEST_ASSERT_TRUE(dob_rshift_rnd_s64(-1, 2) == 0);   /* -0.25 -> 0 */
    TEST_ASSERT_TRUE(dob_rshift_rnd_s64(-2, 2) == 0);   /* -0.5 -> 0 */
    TEST_ASSERT_TRUE(dob_rshift_rnd_s64(-3, 2) == -1);  /* -0.75 -> -1 */
    TEST_ASSERT_TRUE(dob_rshift_rnd_s64(-((int64_t)1 << 61), 31) == -((int64_t)1 << 30));
    TEST_ASSERT_TRUE(dob_rshift_rnd_s64(7, 0) == 7);
    TEST_ASSERT_EQUAL_INT(-1, dob_rshift_rnd_s32(-3, 1));
    TEST_ASSERT_EQUAL_INT(-2, dob_rshift_rnd_s32(-5, 1));
    TEST_ASSERT_EQUAL_INT(2, dob_rshift_rnd_s32(3, 1));
    TEST_ASSERT_EQUAL_INT(-(1 << 14), dob_rshift_rnd_s32(-(1 << 29), 15));
}

static void test_saturating_sub_and_mul(void)
{
    TEST_ASSERT_TRUE(dob_sub_sat_q31(INT32_MAX, -1) == INT32_MAX);
    TEST_ASSERT_TRUE(dob_sub_sat_q31(INT32_MIN, 1) == INT32_MIN);
    TEST_ASSERT_TRUE(dob_sub_sat_q31(0, INT32_MIN) == INT32_MAX);
    TEST_ASSERT_EQUAL_INT(INT16_MAX, dob_sub_sat_q15(0, INT16_MIN));
    TEST_ASSERT_EQUAL_INT(INT16_MIN, dob_sub_sat_q15(INT16_MIN, 1));
    TEST_ASSERT_TRUE(dob_mul_q31(INT32_MIN, INT32_MIN) == INT32_MAX);  /* (-1)(-1) saturates */
    TEST_ASSERT_TRUE(dob_mul_q31(INT32_MIN, INT32_MAX) == -INT32_MAX);
    TEST_ASSERT_TRUE(dob_mul_q31(1 << 30, 1 << 30) == (1 << 29));       /* 0.5 * 0.5 */
    TEST_ASSERT_EQUAL_INT(INT16_MAX, dob_mul_q15(INT16_MIN, INT16_MIN));
    TEST_ASSERT_EQUAL_INT(-8192, dob_mul_q15(-16384, 16384));           /* -0.5 * 0.5 */
}

static void test_rows_q31_shift_and_saturation(void)
{
    /* row 0: [1.5, -0.25] in Q29 (shift 2); row 1: [-1.0, -1.0] in Q30 (shift 1) */
    const int32_t coef[4] = {3 << 28, -(1 << 27), -(1 << 30), -(1 << 30)};
    const int8_t shift[2] = {2, 1};
    const int32_t v[2] = {1 << 30, INT32_MIN};   /* 0.5, -1.0 */
    int32_t out[2];
    dob_rows_q31(coef, shift, 2, 2, v, out);
    TEST_ASSERT_TRUE(out[0] == INT32_MAX);          /* 1.5 * 0.5 + 0.25 = 1.0: saturates */
    TEST_ASSERT_TRUE(out[1] == (1 << 30));          /* -0.5 + 1.0 = 0.5 */
}

static void test_rows_q15_negative_rounding(void)
{
    const int16_t coef[2] = {-(1 << 14), 1};       /* Q15 (shift 0): -0.5, 2^-15 */
    const int8_t shift[1] = {0};
    const int16_t v[2] = {1, 1};
    int16_t out[1];
    dob_rows_q15(coef, shift, 1, 2, v, out);
    /* acc = -16384 + 1 = -16383; >> 15 with rounding: -0.49997 -> 0 */
    TEST_ASSERT_EQUAL_INT(0, out[0]);
}

static void test_rows_f32(void)
{
    const float coef[3] = {0.5f, -2.0f, 1.0f};
    const float v[3] = {2.0f, 0.25f, -3.0f};
    float out[1];
    dob_rows_f32(coef, 1, 3, v, out);
    TEST_ASSERT_TRUE(out[0] == -2.5f);
}

/* reference: floor((acc + 2^(s-1)) / 2^s) by integer division, then clamp; no intermediate
 * leaves the int64 range (floor quotient and remainder of acc, then the rounding carry) */
static int64_t ref_rnd(int64_t acc, unsigned s)
{
    int64_t d = (int64_t)1 << s;
    int64_t q = acc / d;
    int64_t r = acc % d;
    if (r < 0) {
        q -= 1;
        r += d;
    }
    return q + ((r >= (d >> 1)) ? 1 : 0);
}

static void test_rnd_sat_q31_matches_floor_division(void)
{
    uint64_t st = 88172645463325252ull;
    unsigned s;
    int i;
    for (s = 1; s <= 39; s++) {
        for (i = 0; i < 4000; i++) {
            int64_t acc;
            int64_t r;
            st ^= st << 13; st ^= st >> 7; st ^= st << 17;
            acc = (int64_t)(st >> 1) - (int64_t)(((uint64_t)1 << 62) - 1);   /* |acc| < 2^62 */
            if (i % 4 == 1) acc >>= (i % 60);
            if (i % 4 == 2) acc = -((int64_t)1 << (s - 1)) * (int64_t)(i % 7 - 3);  /* ties */
            r = ref_rnd(acc, s);
            r = r > INT32_MAX ? INT32_MAX : (r < INT32_MIN ? INT32_MIN : r);
            TEST_ASSERT_TRUE(dob_rnd_sat_q31(acc, s) == (int32_t)r);
            if (s <= 62u && acc > -((int64_t)1 << 61) && acc < ((int64_t)1 << 61)) {
                TEST_ASSERT_TRUE(dob_rshift_rnd_s64(acc, s) == ref_rnd(acc, s));
            }
        }
    }
    TEST_ASSERT_TRUE(dob_rnd_sat_q31(((int64_t)1 << 61) - 1, 30u) == INT32_MAX);
    /* the whole int64 range, every shift 1..62 (sign flips at the edge were the old failure) */
    for (s = 1; s <= 62; s++) {
        for (i = 0; i < 3000; i++) {
            int64_t acc;
            int64_t r;
            st ^= st << 13; st ^= st >> 7; st ^= st << 17;
            acc = (int64_t)(st >> 1);
            if (i % 3 == 0) acc = -acc - 1;
            if (i % 5 == 1) acc = INT64_MAX - (int64_t)(st % 4096u);
            if (i % 5 == 2) acc = INT64_MIN + (int64_t)(st % 4096u);
            if (i % 5 == 3 && s < 62u) acc = INT64_MAX - ((int64_t)1 << (s - 1)) + (int64_t)(st % 5u) - 2;
            r = ref_rnd(acc, s);
            r = r > INT32_MAX ? INT32_MAX : (r < INT32_MIN ? INT32_MIN : r);
            TEST_ASSERT_TRUE(dob_rnd_sat_q31(acc, s) == (int32_t)r);
        }
    }
    TEST_ASSERT_TRUE(dob_rnd_sat_q31(INT64_MAX, 32u) == INT32_MAX);
    TEST_ASSERT_TRUE(dob_rnd_sat_q31(INT64_MAX - ((int64_t)1 << 31) + 1, 32u) == INT32_MAX);
    TEST_ASSERT_TRUE(dob_rnd_sat_q31(INT64_MAX - ((int64_t)1 << 31), 32u) == INT32_MAX);
    TEST_ASSERT_TRUE(dob_rnd_sat_q31(INT64_MAX - ((int64_t)1 << 31) - 1, 32u) == INT32_MAX);
    TEST_ASSERT_TRUE(dob_rnd_sat_q31(INT64_MIN, 32u) == INT32_MIN);
    TEST_ASSERT_TRUE(dob_rnd_sat_q31(INT64_MAX, 33u) == (1 << 30));
    TEST_ASSERT_TRUE(dob_rnd_sat_q31(INT64_MIN, 62u) == -2);
    TEST_ASSERT_TRUE(dob_rnd_sat_q31(-((int64_t)1 << 61), 30u) == INT32_MIN);
    TEST_ASSERT_TRUE(dob_rnd_sat_q31(-((int64_t)1 << 61) - ((int64_t)1 << 29), 30u) == INT32_MIN);
}

static void test_rnd_sat_q15_matches_floor_division(void)
{
    int32_t acc;
    unsigned s;
    for (s = 1; s <= 23; s++) {
        for (acc = -(1 << 30); acc < (1 << 30) - 40000; acc += 40009) {
            int64_t r = ref_rnd(acc, s);
            r = r > INT16_MAX ? INT16_MAX : (r < INT16_MIN ? INT16_MIN : r);
            TEST_ASSERT_TRUE(dob_rnd_sat_q15(acc, s) == (int16_t)r);
        }
        TEST_ASSERT_TRUE(dob_rnd_sat_q15(-(1 << (s - 1)), s) == 0);      /* -0.5 -> 0 */
        TEST_ASSERT_TRUE(dob_rnd_sat_q15(-(3 << (s - 1)), s) == -1);     /* -1.5 -> -1 */
    }
    /* the whole int32 range near both ends, every shift 1..30 */
    for (s = 1; s <= 30; s++) {
        int32_t k;
        for (k = 0; k < 70000; k++) {
            const int32_t hi = INT32_MAX - k;
            const int32_t lo = INT32_MIN + k;
            int64_t r = ref_rnd(hi, s);
            r = r > INT16_MAX ? INT16_MAX : (r < INT16_MIN ? INT16_MIN : r);
            TEST_ASSERT_TRUE(dob_rnd_sat_q15(hi, s) == (int16_t)r);
            r = ref_rnd(lo, s);
            r = r > INT16_MAX ? INT16_MAX : (r < INT16_MIN ? INT16_MIN : r);
            TEST_ASSERT_TRUE(dob_rnd_sat_q15(lo, s) == (int16_t)r);
        }
    }
    TEST_ASSERT_EQUAL_INT(INT16_MAX, dob_rnd_sat_q15(INT32_MAX, 16u));
    TEST_ASSERT_EQUAL_INT(INT16_MAX, dob_rnd_sat_q15(INT32_MAX - 32767, 16u));
    TEST_ASSERT_EQUAL_INT(1 << 14, dob_rnd_sat_q15(INT32_MAX, 17u));
}

long m0_mac_mismatches(void);

static void test_m0_mac_and_rounding_match_int64(void)
{
    TEST_ASSERT_EQUAL_INT(0, (int)m0_mac_mismatches());
}

static void test_finite_f32(void)
{
    volatile float zero = 0.0f;
    TEST_ASSERT_TRUE(dob_finite_f32(1.0f));
    TEST_ASSERT_TRUE(dob_finite_f32(-DOB_F32_MAX));
    TEST_ASSERT_FALSE(dob_finite_f32(1.0f / zero));
    TEST_ASSERT_FALSE(dob_finite_f32(-1.0f / zero));
    TEST_ASSERT_FALSE(dob_finite_f32(zero / zero));
}

int main(void)
{
    UNITY_BEGIN();
    RUN_TEST(test_sat_q31_edges);
    RUN_TEST(test_sat_q15_edges);
    RUN_TEST(test_rounding_shift_ties_up_including_negatives);
    RUN_TEST(test_saturating_sub_and_mul);
    RUN_TEST(test_rows_q31_shift_and_saturation);
    RUN_TEST(test_rows_q15_negative_rounding);
    RUN_TEST(test_rows_f32);
    RUN_TEST(test_rnd_sat_q31_matches_floor_division);
    RUN_TEST(test_rnd_sat_q15_matches_floor_division);
    RUN_TEST(test_finite_f32);
    RUN_TEST(test_m0_mac_and_rounding_match_int64);
    return UNITY_END();
}
