/*
 * dob_rows.h - matrix-vector kernels of dobgen's state-space controllers,
 * one function per number format (dob_rows_<type>).
 */
#ifndef DOB_ROWS_H
#define DOB_ROWS_H

#include <stdint.h>

/* out[i] = sum_j coef[i*cols + j] * v[j], float32. */
void dob_rows_f32(const float *coef, int rows, int cols, const float *v, float *out);

/*
 * Q31 rows: coef row i is in Q(31 - shift[i]); v is Q31; out is Q31.
 * Scaling and overflow: the products (< 2^62) are accumulated exactly in
 * int64. The generator picks shift[i] >= log2(l1 norm of row i), so every
 * partial sum stays below 2^62: the accumulator cannot overflow. The sum is
 * shifted right by 31 - shift[i], rounded to nearest (ties up) and saturated.
 */
void dob_rows_q31(const int32_t *coef, const int8_t *shift, int rows, int cols, const int32_t *v,
                  int32_t *out);

/*
 * Q15 rows: coef row i is in Q(15 - shift[i]); v is Q15; out is Q15.
 * Scaling and overflow: products (< 2^30) are accumulated in int32; with
 * shift[i] >= log2(l1 norm of row i) every partial sum stays below 2^30 plus
 * the coefficient rounding (< cols * 2^14), far from overflow. The sum is
 * shifted right by 15 - shift[i], rounded to nearest (ties up) and saturated.
 */
void dob_rows_q15(const int16_t *coef, const int8_t *shift, int rows, int cols, const int16_t *v,
                  int16_t *out);

#endif /* DOB_ROWS_H */
