/*
 * dob_link.h - CAN link layer of the dobgen SIL node: frame layout, CRC, sequence checks.
 *
 * Every frame is a classic CAN frame with 8 data bytes, little endian:
 *   byte 0    sequence counter (8 bit, wraps)
 *   byte 1    flags: sensor - 0; command - status bits below; control - command code
 *   bytes 2-5 value: y (sensor) or u (command) as int32 (q31, q15 sign-extended) or float32 bits
 *   byte 6    lost-frame counter (command, saturates at 255); 0 otherwise
 *   byte 7    CRC-8 (polynomial 0x07, init 0x00) over bytes 0-6
 */
#ifndef DOB_LINK_H
#define DOB_LINK_H

#include <stdint.h>

#define DOB_LINK_DLC 8

/* command-frame status bits */
#define DOB_ST_SAT 0x01u     /* u reached the output limit (saturation) */
#define DOB_ST_LOST 0x02u    /* sensor frames were lost before this one (sequence gap) */
#define DOB_ST_ORDER 0x04u   /* a duplicate or out-of-order sensor frame was ignored */
#define DOB_ST_CRC 0x08u     /* a corrupted frame was received and ignored */
#define DOB_ST_DO_ON 0x10u   /* the disturbance observer is enabled */
#define DOB_ST_ACK 0x20u     /* acknowledges a control frame */

/* control-frame command codes */
#define DOB_CMD_DO_ON 1u
#define DOB_CMD_DO_OFF 2u
#define DOB_CMD_RESET 3u
#define DOB_CMD_STOP 4u

uint8_t dob_crc8(const uint8_t *data, int n);
void dob_link_pack(uint8_t out[DOB_LINK_DLC], uint8_t seq, uint8_t flags, uint32_t value, uint8_t aux);
/* Returns 0 when the CRC matches, -1 otherwise; fields are filled in either case. */
int dob_link_unpack(const uint8_t in[DOB_LINK_DLC], uint8_t *seq, uint8_t *flags, uint32_t *value,
                    uint8_t *aux);

/*
 * Sequence classification against the expected next value:
 * 0 in order, k > 0 that many frames were lost, -1 duplicate or out of order
 * (a frame from the past half of the 8-bit range).
 */
int dob_link_seq_gap(uint8_t expected, uint8_t got);

#endif /* DOB_LINK_H */
