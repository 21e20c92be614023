/*
 * sil_multi_node.c - the multirate SIL controller node: one PES frame in, the n x m commands
 * out, over SocketCAN.
 *
 * usage: sil_multi_node IFNAME [WATCHDOG_MS [START_MS]]
 * CAN identifiers, the channel count SIL_N, the sub-steps SIL_M and the controller come from
 * the generated sil_adapter.c (templates/multi/sil_adapter.*.j2).
 *
 * Per sensor frame (sequence s, the PES e[k]) the node steps the controller once and sends
 * SIL_M x SIL_N command frames, sub-step i = 0 .. SIL_M - 1 and within it channel j: the frame
 * of channel j has the identifier SIL_COMMAND_ID + j and carries sequence s, the status bits,
 * u[i][j] and the sub-step i in byte 6. Handshake, watchdog, control frames and exit codes are
 * those of sil_node.c: READY, acknowledgements and the answer to a corrupted frame (status
 * CRC, sub-step 0xFF) are sent on SIL_COMMAND_ID.
 * Exit codes: 0 stop frame received; 2 bad arguments; 3 watchdog or start-up limit
 *             (plant silent); 4 CAN socket error.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dob_link.h"
#include "dob_socketcan.h"
#include "sil_adapter.h"

#ifndef DOB_ST_READY
#define DOB_ST_READY 0x40u /* the node is up and waits for the plant (start-up handshake) */
#endif

#define SEND_TIMEOUT_MS 1000
#define SUBSTEP_NONE 0xFFu /* byte 6 of a frame that is not a command (ACK, READY, CRC) */

typedef struct {
    int fd;
    sil_ctrl_t ctrl;
    uint8_t expected; /* next sensor sequence number */
    uint8_t pending;  /* status bits for the next command frames */
    uint32_t last_u[SIL_M * SIL_N];
    int started; /* a sensor frame of this run was seen (sequence checks on) */
    int armed;   /* the watchdog applies (sensor frames flow) */
    int wait_ms; /* the receive timeout in force */
} node_t;

static int parse_ms(const char *s, int *out)
{
    char *end = NULL;
    long v = strtol(s, &end, 10);
    if (end == s || *end != '\0' || v < 1 || v > 86400000L) {
        return -1;
    }
    *out = (int)v;
    return 0;
}

static uint8_t status(const node_t *n, uint8_t bits)
{
    return (uint8_t)(bits | (sil_ctrl_do_enabled(&n->ctrl) ? DOB_ST_DO_ON : 0u));
}

static int send_frame(const node_t *n, uint32_t id, uint8_t seq, uint8_t flags, uint32_t value,
                      uint8_t aux)
{
    uint8_t out[8];
    dob_link_pack(out, seq, flags, value, aux);
    if (dob_can_send(n->fd, id, out, DOB_LINK_DLC, SEND_TIMEOUT_MS) != 0) {
        perror("sil_multi_node: send failed");
        return -1;
    }
    return 0;
}

/* A control frame: returns 1 on STOP (acknowledged), 0 to go on, -1 on a socket error. */
static int on_control(node_t *n, uint8_t seq, uint8_t cmd)
{
    if (cmd == DOB_CMD_STOP) {
        (void)send_frame(n, SIL_COMMAND_ID, seq, DOB_ST_ACK, 0u, SUBSTEP_NONE);
        return 1;
    }
    if (cmd == DOB_CMD_DO_ON) {
        sil_ctrl_set_do(&n->ctrl, 1);
    } else if (cmd == DOB_CMD_DO_OFF) {
        sil_ctrl_set_do(&n->ctrl, 0);
    } else if (cmd == DOB_CMD_RESET) {
        sil_ctrl_reset(&n->ctrl);
        n->started = 0;
        n->pending = 0u;
    }
    n->armed = 0;
    return send_frame(n, SIL_COMMAND_ID, seq, status(n, DOB_ST_ACK), 0u, SUBSTEP_NONE);
}

/* A sensor frame: sequence checks, one controller step, the SIL_M x SIL_N command frames. */
static int on_sensor(node_t *n, uint8_t seq, uint32_t value)
{
    int sat = 0;
    unsigned i;
    unsigned j;
    uint8_t st;
    if (n->started) {
        int gap = dob_link_seq_gap(n->expected, seq);
        if (gap < 0) {
            n->pending |= DOB_ST_ORDER; /* duplicate / out of order: ignored */
            return 0;
        }
        if (gap > 0) {
            n->pending |= DOB_ST_LOST;
        }
    }
    n->started = 1;
    n->armed = 1;
    n->expected = (uint8_t)(seq + 1u);
    sil_ctrl_step(&n->ctrl, value, n->last_u, &sat);
    if (sat) {
        n->pending |= DOB_ST_SAT;
    }
    st = status(n, n->pending);
    for (i = 0u; i < SIL_M; i++) {
        for (j = 0u; j < SIL_N; j++) {
            if (send_frame(n, SIL_COMMAND_ID + j, seq, st, n->last_u[i * SIL_N + j],
                           (uint8_t)i) != 0) {
                return -1;
            }
        }
    }
    n->pending = 0u;
    return 0;
}

static int serve(node_t *n, int watchdog_ms, int start_ms)
{
    for (;;) {
        uint8_t buf[8];
        uint32_t id;
        int dlc;
        uint8_t seq;
        uint8_t flags;
        uint32_t value;
        uint8_t aux;
        int wait_ms = n->armed ? watchdog_ms : start_ms;
        int r;
        if (wait_ms != n->wait_ms) {
            if (dob_can_set_timeout(n->fd, wait_ms) != 0) {
                perror("sil_multi_node: cannot set the receive timeout");
                return 4;
            }
            n->wait_ms = wait_ms;
        }
        r = dob_can_recv(n->fd, &id, buf, &dlc);
        if (r == 0) {
            if (n->armed) {
                fprintf(stderr, "sil_multi_node: watchdog: no frame for %d ms during a run\n",
                        wait_ms);
            } else {
                fprintf(stderr,
                        "sil_multi_node: start-up limit: no frame from the plant within %d ms\n",
                        wait_ms);
            }
            return 3;
        }
        if (r < 0) {
            perror("sil_multi_node: receive failed");
            return 4;
        }
        if (dlc != DOB_LINK_DLC || dob_link_unpack(buf, &seq, &flags, &value, &aux) != 0) {
            /* corrupted: do not step; answer at once so the plant side knows */
            n->pending |= DOB_ST_CRC;
            if (send_frame(n, SIL_COMMAND_ID, buf[0], status(n, n->pending), 0u, SUBSTEP_NONE) !=
                0) {
                return 4;
            }
            n->pending = 0u;
            continue;
        }
        if (id == SIL_CONTROL_ID) {
            r = on_control(n, seq, flags);
            if (r != 0) {
                return r > 0 ? 0 : 4;
            }
        } else if (on_sensor(n, seq, value) != 0) {
            return 4;
        }
    }
}

int main(int argc, char **argv)
{
    uint32_t ids[2];
    int watchdog_ms = 2000;
    int start_ms = 300000;
    int rc;
    node_t n;

    if (argc < 2 || argc > 4 || (argc > 2 && parse_ms(argv[2], &watchdog_ms) != 0) ||
        (argc > 3 && parse_ms(argv[3], &start_ms) != 0)) {
        fprintf(stderr, "usage: %s IFNAME [WATCHDOG_MS [START_MS]]  (1..86400000 ms each)\n",
                argv[0]);
        return 2;
    }
    memset(&n, 0, sizeof(n));
    ids[0] = SIL_SENSOR_ID;
    ids[1] = SIL_CONTROL_ID;
    n.fd = dob_can_open(argv[1], ids, 2);
    if (n.fd < 0) {
        perror("sil_multi_node: cannot open CAN socket");
        return 4;
    }
    sil_ctrl_init(&n.ctrl);
    if (send_frame(&n, SIL_COMMAND_ID, 0u, status(&n, DOB_ST_READY), 0u, SUBSTEP_NONE) != 0) {
        dob_can_close(n.fd);
        return 4;
    }
    rc = serve(&n, watchdog_ms, start_ms);
    dob_can_close(n.fd);
    return rc;
}
