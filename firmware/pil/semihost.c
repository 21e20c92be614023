/* semihost.c - ARM semihosting: console output and exit code, for the PIL images under QEMU. */
#include <stdint.h>

static int semihost(int op, const void *arg)
{
    register int r0 __asm("r0") = op;
    register const void *r1 __asm("r1") = arg;
    __asm volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

void pil_puts(const char *s)
{
    (void)semihost(0x04, s); /* SYS_WRITE0 */
}

void pil_exit(int code)
{
    /* ADP_Stopped_ApplicationExit with the exit code */
    uint32_t block[2];
    block[0] = 0x20026u;
    block[1] = (uint32_t)code;
    (void)semihost(0x20, block); /* SYS_EXIT_EXTENDED: reason and exit code */
}
