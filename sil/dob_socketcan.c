#define _DEFAULT_SOURCE
#include "dob_socketcan.h"

#include <errno.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <time.h>
#include <unistd.h>

int dob_can_open(const char *ifname, const uint32_t *ids, int nids)
{
    struct sockaddr_can addr;
    struct ifreq ifr;
    struct can_filter flt[8];
    int fd;
    int i;
    if (nids > 8) {
        return -1;
    }
    fd = socket(PF_CAN, SOCK_RAW, CAN_RAW);
    if (fd < 0) {
        return -1;
    }
    memset(&ifr, 0, sizeof(ifr));
    strncpy(ifr.ifr_name, ifname, IFNAMSIZ - 1);
    if (ioctl(fd, SIOCGIFINDEX, &ifr) < 0) {
        close(fd);
        return -1;
    }
    for (i = 0; i < nids; i++) {
        flt[i].can_id = ids[i];
        flt[i].can_mask = CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG;
    }
    if (setsockopt(fd, SOL_CAN_RAW, CAN_RAW_FILTER, flt, (socklen_t)(sizeof(flt[0]) * (size_t)nids)) < 0) {
        close(fd);
        return -1;
    }
    memset(&addr, 0, sizeof(addr));
    addr.can_family = AF_CAN;
    addr.can_ifindex = ifr.ifr_ifindex;
    if (bind(fd, (struct sockaddr *)&addr, sizeof(addr)) < 0) {
        close(fd);
        return -1;
    }
    return fd;
}

int dob_can_set_timeout(int fd, int timeout_ms)
{
    struct timeval tv;
    tv.tv_sec = timeout_ms / 1000;
    tv.tv_usec = (timeout_ms % 1000) * 1000;
    return setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv)) == 0 ? 0 : -1;
}

int dob_can_recv(int fd, uint32_t *id, uint8_t data[8], int *dlc)
{
    struct can_frame f;
    ssize_t n;
    /* one blocking system call; the wait is the socket's receive timeout */
    do {
        n = read(fd, &f, sizeof(f));
    } while (n < 0 && errno == EINTR);
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
        return 0;
    }
    if (n != (ssize_t)sizeof(f)) {
        return -1;
    }
    *id = f.can_id & CAN_SFF_MASK;
    *dlc = f.can_dlc;
    memcpy(data, f.data, 8);
    return 1;
}

int dob_can_send(int fd, uint32_t id, const uint8_t data[8], int dlc, int timeout_ms)
{
    struct can_frame f;
    int waited = 0;
    memset(&f, 0, sizeof(f));
    f.can_id = id;
    f.can_dlc = (uint8_t)dlc;
    memcpy(f.data, data, 8);
    for (;;) {
        ssize_t n = write(fd, &f, sizeof(f));
        if (n == (ssize_t)sizeof(f)) {
            return 0;
        }
        if (n < 0 && (errno == ENOBUFS || errno == EAGAIN)) {
            /* the TX queue is full: wait and retry (pacing), never drop */
            struct timespec ts;
            ts.tv_sec = 0;
            ts.tv_nsec = 200000L;
            nanosleep(&ts, NULL);
            waited += 1;
            if (waited * 0.2 > timeout_ms) {
                return -1;
            }
            continue;
        }
        if (n < 0 && errno == EINTR) {
            continue;
        }
        return -1;
    }
}

void dob_can_close(int fd)
{
    close(fd);
}
