/* ARM semihosting calls and a few formatting helpers: see semihost.h. */
#include "semihost.h"

int semihost_call(int op, const void *arg)
{
    register int r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    /* "memory": the host reads (SYS_WRITE0) or writes the block behind r1 */
    __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

void semihost_write0(const char *text)
{
    semihost_call(SEMIHOST_SYS_WRITE0, text);
}

void semihost_exit(int code)
{
    if (code == 0) {
        /* AArch32 SYS_EXIT takes the reason itself in r1, not a block */
        semihost_call(SEMIHOST_SYS_EXIT, (const void *)SEMIHOST_ADP_STOPPED_APPLICATION_EXIT);
    } else {
        const uint32_t block[2] = {SEMIHOST_ADP_STOPPED_APPLICATION_EXIT, (uint32_t)code};
        semihost_call(SEMIHOST_SYS_EXIT_EXTENDED, block);
        /* a host without the extension: any other reason stops with status 1 */
        semihost_call(SEMIHOST_SYS_EXIT, (const void *)0x20023);
    }
    for (;;) {
    }
}

char *semihost_fmt_u32(char *buf, uint32_t v)
{
    char tmp[10];
    int n = 0;
    do {
        tmp[n++] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v != 0u);
    for (int i = 0; i < n; ++i) {
        buf[i] = tmp[n - 1 - i];
    }
    buf[n] = '\0';
    return buf;
}

char *semihost_fmt_hex32(char *buf, uint32_t v)
{
    static const char digits[] = "0123456789abcdef";
    buf[0] = '0';
    buf[1] = 'x';
    for (int i = 0; i < 8; ++i) {
        buf[2 + i] = digits[(v >> (28 - 4 * i)) & 0xfu];
    }
    buf[10] = '\0';
    return buf;
}
