/* Unity tests of the hand-written runtime: the fixed-point helpers at their edges (dob_fixed.h)
 * and the CAN link framing (dob_link.c). */
#include <stdint.h>
#include "unity.h"
#include "dob_fixed.h"
#include "dob_link.h"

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

/* CRC-8 with polynomial 0x07, init 0, no reflection (CRC-8/SMBUS): its published check value
 * over the ASCII digits "123456789" is 0xF4; the empty message gives the init value */
static void test_crc8_check_value(void)
{
    const uint8_t digits[9] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
    TEST_ASSERT_EQUAL_HEX8(0xF4, dob_crc8(digits, 9));
    TEST_ASSERT_EQUAL_HEX8(0x00, dob_crc8(digits, 0));
}

static void test_link_pack_layout_and_round_trip(void)
{
    uint8_t f[DOB_LINK_DLC];
    uint8_t seq;
    uint8_t flags;
    uint32_t value;
    uint8_t aux;
    dob_link_pack(f, 0xA5u, DOB_ST_SAT | DOB_ST_DO_ON, 0x80000001u, 7u);
    /* little endian value in bytes 2-5, CRC over bytes 0-6 in byte 7 */
    TEST_ASSERT_EQUAL_HEX8(0xA5, f[0]);
    TEST_ASSERT_EQUAL_HEX8(0x11, f[1]);
    TEST_ASSERT_EQUAL_HEX8(0x01, f[2]);
    TEST_ASSERT_EQUAL_HEX8(0x00, f[3]);
    TEST_ASSERT_EQUAL_HEX8(0x00, f[4]);
    TEST_ASSERT_EQUAL_HEX8(0x80, f[5]);
    TEST_ASSERT_EQUAL_HEX8(7, f[6]);
    TEST_ASSERT_EQUAL_HEX8(dob_crc8(f, 7), f[7]);
    TEST_ASSERT_EQUAL_INT(0, dob_link_unpack(f, &seq, &flags, &value, &aux));
    TEST_ASSERT_EQUAL_HEX8(0xA5, seq);
    TEST_ASSERT_EQUAL_HEX8(0x11, flags);
    TEST_ASSERT_TRUE(value == 0x80000001u);
    TEST_ASSERT_EQUAL_HEX8(7, aux);
}

/* a CRC-8 with a nonzero polynomial detects every single-bit error in a frame this short */
static void test_link_unpack_detects_every_single_bit_error(void)
{
    uint8_t f[DOB_LINK_DLC];
    uint8_t seq;
    uint8_t flags;
    uint32_t value;
    uint8_t aux;
    int byte;
    int bit;
    long missed = 0;
    dob_link_pack(f, 3u, 0u, 0x12345678u, 0u);
    for (byte = 0; byte < DOB_LINK_DLC; byte++) {
        for (bit = 0; bit < 8; bit++) {
            f[byte] ^= (uint8_t)(1u << bit);
            if (dob_link_unpack(f, &seq, &flags, &value, &aux) != -1) {
                missed++;
            }
            f[byte] ^= (uint8_t)(1u << bit);
        }
    }
    TEST_ASSERT_EQUAL_INT(0, missed);
    TEST_ASSERT_EQUAL_INT(0, dob_link_unpack(f, &seq, &flags, &value, &aux));
}

static void test_link_seq_gap_across_the_wrap(void)
{
    TEST_ASSERT_EQUAL_INT(0, dob_link_seq_gap(10u, 10u));     /* in order */
    TEST_ASSERT_EQUAL_INT(1, dob_link_seq_gap(10u, 11u));     /* one frame lost */
    TEST_ASSERT_EQUAL_INT(2, dob_link_seq_gap(255u, 1u));     /* 255 -> 0 -> 1: across the wrap */
    TEST_ASSERT_EQUAL_INT(127, dob_link_seq_gap(0u, 127u));   /* the largest gap counted */
    TEST_ASSERT_EQUAL_INT(-1, dob_link_seq_gap(0u, 128u));    /* the past half: out of order */
    TEST_ASSERT_EQUAL_INT(-1, dob_link_seq_gap(11u, 10u));    /* a duplicate of the last one */
    TEST_ASSERT_EQUAL_INT(-1, dob_link_seq_gap(1u, 255u));    /* before the wrap */
}

int main(void)
{
    UNITY_BEGIN();
    RUN_TEST(test_sat_q31_edges);
    RUN_TEST(test_sat_q15_edges);
    RUN_TEST(test_rounding_shift_ties_up_including_negatives);
    RUN_TEST(test_saturating_sub_and_mul);
    RUN_TEST(test_rnd_sat_q31_matches_floor_division);
    RUN_TEST(test_rnd_sat_q15_matches_floor_division);
    RUN_TEST(test_finite_f32);
    RUN_TEST(test_m0_mac_and_rounding_match_int64);
    RUN_TEST(test_crc8_check_value);
    RUN_TEST(test_link_pack_layout_and_round_trip);
    RUN_TEST(test_link_unpack_detects_every_single_bit_error);
    RUN_TEST(test_link_seq_gap_across_the_wrap);
    return UNITY_END();
}
