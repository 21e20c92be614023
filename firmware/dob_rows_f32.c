#include "dob_rows.h"

void dob_rows_f32(const float *coef, int rows, int cols, const float *v, float *out)
{
    int i;
    int j;
    for (i = 0; i < rows; i++) {
        float acc = 0.0f;
        const float *r = &coef[i * cols];
        for (j = 0; j < cols; j++) {
            acc += r[j] * v[j];
        }
        out[i] = acc;
    }
}
