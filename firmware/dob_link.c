#include "dob_link.h"

uint8_t dob_crc8(const uint8_t *data, int n)
{
    uint8_t crc = 0;
    int i;
    int b;
    for (i = 0; i < n; i++) {
        crc ^= data[i];
        for (b = 0; b < 8; b++) {
            unsigned v = (unsigned)crc << 1;
            crc = (uint8_t)((crc & 0x80u) ? (v ^ 0x07u) : v);
        }
    }
    return crc;
}

void dob_link_pack(uint8_t out[DOB_LINK_DLC], uint8_t seq, uint8_t flags, uint32_t value, uint8_t aux)
{
    out[0] = seq;
    out[1] = flags;
    out[2] = (uint8_t)(value & 0xffu);
    out[3] = (uint8_t)((value >> 8) & 0xffu);
    out[4] = (uint8_t)((value >> 16) & 0xffu);
    out[5] = (uint8_t)((value >> 24) & 0xffu);
    out[6] = aux;
    out[7] = dob_crc8(out, 7);
}

int dob_link_unpack(const uint8_t in[DOB_LINK_DLC], uint8_t *seq, uint8_t *flags, uint32_t *value,
                    uint8_t *aux)
{
    *seq = in[0];
    *flags = in[1];
    *value = (uint32_t)in[2] | ((uint32_t)in[3] << 8) | ((uint32_t)in[4] << 16) | ((uint32_t)in[5] << 24);
    *aux = in[6];
    return (dob_crc8(in, 7) == in[7]) ? 0 : -1;
}

int dob_link_seq_gap(uint8_t expected, uint8_t got)
{
    const uint8_t d = (uint8_t)(got - expected);
    int r = -1;
    if (d < 128u) {
        r = (int)d;   /* 0: in sequence */
    }
    return r;
}
