#include "dob_rows.h"
#include "dob_fixed.h"

void dob_rows_q15(const int16_t *coef, const int8_t *shift, int rows, int cols, const int16_t *v,
                  int16_t *out)
{
    int i;
    int j;
    for (i = 0; i < rows; i++) {
        int32_t acc = 0;
        const int16_t *r = &coef[i * cols];
        for (j = 0; j < cols; j++) {
            acc += (int32_t)r[j] * (int32_t)v[j];
        }
        out[i] = dob_sat_q15(dob_rshift_rnd_s32(acc, 15 - (int)shift[i]));
    }
}
