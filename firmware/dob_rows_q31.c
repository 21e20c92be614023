#include "dob_rows.h"
#include "dob_fixed.h"

void dob_rows_q31(const int32_t *coef, const int8_t *shift, int rows, int cols, const int32_t *v,
                  int32_t *out)
{
    int i;
    int j;
    for (i = 0; i < rows; i++) {
        int64_t acc = 0;
        const int32_t *r = &coef[i * cols];
        for (j = 0; j < cols; j++) {
            acc += (int64_t)r[j] * (int64_t)v[j];
        }
        out[i] = dob_sat_q31(dob_rshift_rnd_s64(acc, 31 - (int)shift[i]));
    }
}
