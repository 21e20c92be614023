/* dob_socketcan.h - minimal SocketCAN driver (raw AF_CAN socket) for the SIL node. */
#ifndef DOB_SOCKETCAN_H
#define DOB_SOCKETCAN_H

#include <stdint.h>

/* Open a raw CAN socket on ifname that receives only ids[0..nids-1]. Returns fd or -1. */
int dob_can_open(const char *ifname, const uint32_t *ids, int nids);
/* How long dob_can_recv waits (the socket's receive timeout, 1..): 0 done, -1 error. */
int dob_can_set_timeout(int fd, int timeout_ms);
/* Receive one frame in one system call, waiting at most the timeout set last.
 * 1 frame, 0 timeout, -1 error. */
int dob_can_recv(int fd, uint32_t *id, uint8_t data[8], int *dlc);
/* Send one frame; on ENOBUFS waits for the queue to drain (pacing) instead of dropping.
 * 0 sent, -1 error or no progress within timeout_ms. */
int dob_can_send(int fd, uint32_t id, const uint8_t data[8], int dlc, int timeout_ms);
void dob_can_close(int fd);

#endif /* DOB_SOCKETCAN_H */
