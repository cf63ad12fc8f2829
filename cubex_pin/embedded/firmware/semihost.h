/* ARM semihosting (bkpt 0xab on M-profile) for output and exit under QEMU or a debugger.
 *
 * Operations used (ARM "Semihosting for AArch32 and AArch64", v3.0, section 6):
 *   SYS_WRITE0 0x04        write a NUL-terminated string to the host console
 *   SYS_EXIT   0x18        stop; r1 = ADP_Stopped_ApplicationExit (0x20026) -> exit 0
 *   SYS_EXIT_EXTENDED 0x20 stop with a status code (parameter block {reason, code})
 * On real hardware without a debugger attached, bkpt escalates to HardFault: the
 * hardware HAL (hal_stm32f4_discovery.c) therefore does not call these.
 */
#ifndef CUBEX_SEMIHOST_H
#define CUBEX_SEMIHOST_H

#include <stdint.h>

#define SEMIHOST_SYS_WRITE0 0x04
#define SEMIHOST_SYS_EXIT 0x18
#define SEMIHOST_SYS_EXIT_EXTENDED 0x20
#define SEMIHOST_ADP_STOPPED_APPLICATION_EXIT 0x20026

/* One semihosting call: operation in r0, argument pointer in r1, result in r0. */
int semihost_call(int op, const void *arg);
/* Write a NUL-terminated string to the host's console (QEMU: its stdout/stderr). */
void semihost_write0(const char *text);
/* Stop the emulator with `code` as its exit status (0 = success). */
void semihost_exit(int code) __attribute__((noreturn));

/* Text formatting without stdio (keeps newlib's printf out of the flash figure). */
/* Write the decimal digits of v into buf (at least 11 bytes); returns buf. */
char *semihost_fmt_u32(char *buf, uint32_t v);
/* Write "0x" and 8 hex digits of v into buf (at least 11 bytes); returns buf. */
char *semihost_fmt_hex32(char *buf, uint32_t v);

#endif
