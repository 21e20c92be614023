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
    return UNITY_END();
}
